#!/usr/bin/env python3
"""Drive an ONVIF camera (or our emulator) with the third-party client onvif-zeep-async 4.3.0.

Run with the python of a venv that has `onvif-zeep-async==4.3.0` (see requirements.txt):

    onvif_client.py --host H --port P --user U --password PW SCENARIO...

Output contract (stdout, one JSON object per line, nothing else on stdout):

    {"step": "connect", "ok": true, "result": {"xaddrs": {...}}, "error": null}
    {"step": "<scenario as given>", "ok": bool, "result": <value or null>, "error": <str or null>}

* The first line is always the "connect" step: GetSystemDateAndTime (no auth; adjust_time),
  GetServices (GetCapabilities if that fails), then the media and PTZ service clients.
  On failure it has ok=false and the script exits with status 2 (a wrong password shows
  up here, as the SOAP fault text, e.g. "Sender not Authorized").
* Then every scenario runs in order; the exit status is 0 even if some failed.

Scenarios: profiles | relative:X,Y | continuous:X,Y,TIMEOUT_S | stop | presets |
goto:TOKEN | status | info

PTZ scenarios use the first profile that has a PTZConfiguration (else the first profile),
found with one GetProfiles call the first time one is needed, or --profile TOKEN.
--timeout S (default 20) bounds connect and each scenario; the library's own HTTP
timeout is 90 s.
"""

import argparse
import asyncio
import datetime as dt
import json
import logging
import os
import sys
import traceback

# Before the client library is imported: it may print to stdout, which
# carries our JSON lines only.
from step_output import emit  # noqa: E402


def _floats(text, count):
    parts = [float(p) for p in text.split(",")]
    if len(parts) != count:
        raise ValueError(f"expected {count} comma-separated numbers, got {text!r}")
    return parts


def _error_text(err):
    # zeep.exceptions.Fault carries the SOAP Reason text in .message; ONVIFError
    # prefixes "Unknown error: ". Either way str() is what a user would see.
    if isinstance(err, asyncio.TimeoutError):
        return "timed out"
    return str(err) or repr(err)


class Session:
    def __init__(self, args):
        self.args = args
        self.cam = None
        self.media = None
        self.ptz = None
        self.devicemgmt = None
        self._profile = args.profile

    async def connect(self):
        import onvif
        from onvif import ONVIFCamera

        # The package's own WSDL folder, passed explicitly (older releases had a
        # wrong default path).
        wsdl_dir = os.path.join(os.path.dirname(onvif.__file__), "wsdl")
        a = self.args
        # adjust_time: read the camera clock first (GetSystemDateAndTime, no auth) and
        # shift WS-Security Created by the offset. no_cache: don't create zeep's sqlite
        # cache file under $HOME (only used for remote schema imports; none here).
        self.cam = ONVIFCamera(
            a.host, a.port, a.user, a.password, wsdl_dir=wsdl_dir, adjust_time=True, no_cache=True
        )
        await self.cam.update_xaddrs()
        self.devicemgmt = await self.cam.create_devicemgmt_service()
        self.ptz = await self.cam.create_ptz_service()
        self.media = await self.cam.create_media_service()
        return {"xaddrs": dict(self.cam.xaddrs)}

    async def close(self):
        if self.cam is not None:
            await self.cam.close()

    async def profile_token(self):
        if self._profile is None:
            profiles = await self.media.GetProfiles()
            if not profiles:
                raise RuntimeError("GetProfiles returned no profiles")
            self._profile = self._pick_profile(profiles)
        return self._profile

    @staticmethod
    def _pick_profile(profiles):
        with_ptz = [p for p in profiles if getattr(p, "PTZConfiguration", None) is not None]
        return (with_ptz or profiles)[0].token

    async def run(self, scenario):
        name, _, arg = scenario.partition(":")
        if name == "profiles":
            profiles = await self.media.GetProfiles()
            if self._profile is None and profiles:
                self._profile = self._pick_profile(profiles)  # saves a GetProfiles later
            return [{"token": p.token, "name": p.Name} for p in profiles]
        if name == "relative":
            x, y = _floats(arg, 2)
            await self.ptz.RelativeMove(
                {"ProfileToken": await self.profile_token(), "Translation": {"PanTilt": {"x": x, "y": y}}}
            )
            return None
        if name == "continuous":
            x, y, timeout_s = _floats(arg, 3)
            await self.ptz.ContinuousMove(
                {
                    "ProfileToken": await self.profile_token(),
                    "Velocity": {"PanTilt": {"x": x, "y": y}},
                    # xs:duration; zeep writes a timedelta as e.g. PT1S
                    "Timeout": dt.timedelta(seconds=timeout_s),
                }
            )
            return None
        if name == "stop":
            await self.ptz.Stop({"ProfileToken": await self.profile_token(), "PanTilt": True, "Zoom": False})
            return None
        if name == "presets":
            presets = await self.ptz.GetPresets({"ProfileToken": await self.profile_token()})
            return [{"token": p.token, "name": p.Name} for p in presets or []]
        if name == "goto":
            await self.ptz.GotoPreset({"ProfileToken": await self.profile_token(), "PresetToken": arg})
            return None
        if name == "status":
            st = await self.ptz.GetStatus({"ProfileToken": await self.profile_token()})
            pan_tilt = st.Position.PanTilt if st.Position is not None else None
            move = st.MoveStatus.PanTilt if st.MoveStatus is not None else None
            return {
                "pan": pan_tilt.x if pan_tilt is not None else None,
                "tilt": pan_tilt.y if pan_tilt is not None else None,
                "move_status": move,
                "utc_time": st.UtcTime.isoformat() if st.UtcTime is not None else None,
            }
        if name == "info":
            info = await self.devicemgmt.GetDeviceInformation()
            return {
                k: getattr(info, k, None)
                for k in ("Manufacturer", "Model", "FirmwareVersion", "SerialNumber", "HardwareId")
            }
        raise ValueError(f"unknown scenario {scenario!r}")


async def amain(args):
    session = Session(args)
    try:
        try:
            emit("connect", True, result=await asyncio.wait_for(session.connect(), args.timeout))
        except Exception as err:  # noqa: BLE001 - report any failure as the connect step
            traceback.print_exc(file=sys.stderr)
            emit("connect", False, error=_error_text(err))
            return 2
        for scenario in args.scenarios:
            try:
                emit(scenario, True, result=await asyncio.wait_for(session.run(scenario), args.timeout))
            except Exception as err:  # noqa: BLE001 - one failed step must not stop the rest
                traceback.print_exc(file=sys.stderr)
                emit(scenario, False, error=_error_text(err))
        return 0
    finally:
        await session.close()


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--host", required=True)
    parser.add_argument("--port", type=int, required=True)
    parser.add_argument("--user", required=True)
    parser.add_argument("--password", required=True)
    parser.add_argument("--profile", help="profile token for PTZ calls (skips GetProfiles)")
    # The library's own HTTP timeout is 90 s; fail a step much sooner than that.
    parser.add_argument("--timeout", type=float, default=20.0, help="seconds per step")
    parser.add_argument("--debug", action="store_true", help="log SOAP traffic to stderr")
    parser.add_argument("scenarios", nargs="*")
    args = parser.parse_args()
    logging.basicConfig(stream=sys.stderr, level=logging.DEBUG if args.debug else logging.WARNING)
    sys.exit(asyncio.run(amain(args)))


if __name__ == "__main__":
    main()
