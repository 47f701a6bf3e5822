"""WS-Discovery as Home Assistant's ONVIF integration speaks it: the
WSDiscovery package (LGPL-3.0+), on loopback (which it leaves out of its own
interface list, so it is added by hand).

  wsd_client.py probe SECS          find ONVIF video transmitters
  wsd_client.py publish SECS XADDR NAME HARDWARE
                                    be one, answering probes, for SECS

Prints JSON lines (step_output.py): probe: one "found" step per camera
({endpoint, xaddrs, scopes}); publish: "published" once ready, "done"."""

import ipaddress
import sys
import time

from step_output import emit
from wsdiscovery import QName, Scope
from wsdiscovery.discovery import ThreadedWSDiscovery
from wsdiscovery.publishing import ThreadedWSPublishing

NVT = QName("http://www.onvif.org/ver10/network/wsdl", "NetworkVideoTransmitter", "dn")
LOOPBACK = ipaddress.IPv4Address("127.0.0.1")


def probe(secs):
    wsd = ThreadedWSDiscovery()
    wsd.start()
    wsd.addSourceAddr(LOOPBACK)
    try:
        for s in wsd.searchServices(types=[NVT], timeout=secs):
            emit("found", True, {
                "endpoint": s.getEPR(),
                "xaddrs": s.getXAddrs(),
                "scopes": [sc.getValue() for sc in s.getScopes()],
            })
    finally:
        wsd.stop()
    emit("done", True)


def publish(secs, xaddr, name, hardware):
    wsp = ThreadedWSPublishing()
    wsp.start()
    wsp.addSourceAddr(LOOPBACK)
    scopes = [Scope("onvif://www.onvif.org/name/" + name.replace(" ", "%20")),
              Scope("onvif://www.onvif.org/hardware/" + hardware)]
    wsp.publishService(types=[NVT], scopes=scopes, xAddrs=[xaddr])
    emit("published", True, {"epr": wsp.uuid})
    sys.stderr.flush()
    time.sleep(secs)
    wsp.stop()
    emit("done", True)


if __name__ == "__main__":
    if sys.argv[1] == "probe":
        probe(float(sys.argv[2]))
    else:
        publish(float(sys.argv[2]), sys.argv[3], sys.argv[4], sys.argv[5])
