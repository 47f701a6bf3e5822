#!/usr/bin/env python3
"""A Pushover API for nuni's tests, written from Pushover's public API
documentation (pushover.net/api, /api/receipts): POST /1/messages.json
(form or JSON; emergency priority 2 needs retry >= 30 and expire <= 10800
and returns a receipt), GET /1/receipts/RECEIPT.json?token=, POST
/1/receipts/RECEIPT/cancel.json and POST
/1/receipts/cancel_by_tag/TAG.json (every emergency message sent with that
tag). Checked against the pushover-complete client
(tests/support/pushover_check.py).

For the tests: POST /test/ack/RECEIPT?user=KEY acknowledges as that phone
would; GET /test/messages lists what was received; POST /test/stall?s=N makes
every receipt query and cancel wait N seconds before it is answered (a
stalled Pushover), POST /test/lose
answers the next message with a dropped connection after taking it (a
reply lost on the way back).

Usage: pushover_server.py PORT TOKEN...   -- prints "listening PORT".
"""
import json
import secrets
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import parse_qs, urlparse

tokens = set()
messages = []
receipts = {}
lock = threading.Lock()
stalled = [0.0]
lose_next = threading.Event()


class Handler(BaseHTTPRequestHandler):
    def log_message(self, *args):
        pass

    def answer(self, status, obj):
        data = json.dumps(obj).encode()
        self.send_response(status)
        self.send_header("content-type", "application/json")
        self.send_header("content-length", str(len(data)))
        self.end_headers()
        self.wfile.write(data)

    def params(self):
        length = int(self.headers.get("content-length", "0"))
        raw = self.rfile.read(length).decode()
        if self.headers.get("content-type", "").startswith("application/json"):
            return json.loads(raw or "{}")
        return {k: v[0] for k, v in parse_qs(raw).items()}

    def do_POST(self):
        url = urlparse(self.path)
        p = self.params()
        parts = url.path.strip("/").split("/")
        if url.path == "/test/stall":
            stalled[0] = float(parse_qs(url.query).get("s", ["5"])[0])
            return self.answer(200, {"status": 1})
        if url.path == "/test/lose":
            lose_next.set()
            return self.answer(200, {"status": 1})
        if parts[:2] == ["1", "receipts"]:
            time.sleep(stalled[0])
        if len(parts) == 4 and parts[:3] == ["1", "receipts", "cancel_by_tag"] and parts[3].endswith(".json"):
            tag = parts[3][:-5]
            with lock:
                hit = [receipts[m["receipt"]] for m in messages
                       if m.get("receipt") and tag in str(m.get("tags", "")).split(",")
                       and receipts[m["receipt"]]["token"] == p.get("token")]
                for r in hit:
                    r["cancelled"] = True
            return self.answer(200, {"status": 1, "canceled": len(hit), "request": secrets.token_hex(8)})
        if url.path == "/1/messages.json":
            errors = []
            if p.get("token") not in tokens:
                errors.append("application token is invalid")
            if not p.get("user"):
                errors.append("user identifier is invalid")
            if not p.get("message"):
                errors.append("message cannot be blank")
            prio = int(p.get("priority", 0))
            if prio == 2:
                if int(p.get("retry", 0)) < 30:
                    errors.append("retry must be at least 30 seconds")
                if not 0 < int(p.get("expire", 0)) <= 10800:
                    errors.append("expire must be at most 10800 seconds")
            if errors:
                return self.answer(400, {"status": 0, "errors": errors, "request": secrets.token_hex(8)})
            reply = {"status": 1, "request": secrets.token_hex(8)}
            with lock:
                msg = dict(p, received=time.time())
                if prio == 2:
                    r = secrets.token_hex(15)
                    reply["receipt"] = r
                    msg["receipt"] = r
                    receipts[r] = {"acknowledged": 0, "acknowledged_at": 0, "acknowledged_by": "",
                                   "acknowledged_by_device": "", "expires_at": int(time.time()) + int(p["expire"]),
                                   "cancelled": False, "token": p["token"]}
                messages.append(msg)
            if lose_next.is_set():
                lose_next.clear()
                self.close_connection = True
                return
            return self.answer(200, reply)
        if len(parts) == 4 and parts[:2] == ["1", "receipts"] and parts[3] == "cancel.json":
            with lock:
                r = receipts.get(parts[2])
                if r is None or p.get("token") != r["token"]:
                    return self.answer(400, {"status": 0, "errors": ["receipt not found"]})
                r["cancelled"] = True
            return self.answer(200, {"status": 1, "request": secrets.token_hex(8)})
        if len(parts) == 3 and parts[:2] == ["test", "ack"]:
            user = parse_qs(url.query).get("user", [""])[0]
            with lock:
                r = receipts[parts[2]]
                r.update(acknowledged=1, acknowledged_at=int(time.time()), acknowledged_by=user,
                         acknowledged_by_device="test-phone")
            return self.answer(200, {"status": 1})
        return self.answer(404, {"status": 0, "errors": ["not found"]})

    def do_GET(self):
        url = urlparse(self.path)
        parts = url.path.strip("/").split("/")
        if url.path == "/test/messages":
            with lock:
                out = [dict(m, cancelled=receipts.get(m.get("receipt"), {}).get("cancelled")) for m in messages]
            return self.answer(200, out)
        if len(parts) == 3 and parts[:2] == ["1", "receipts"] and parts[2].endswith(".json"):
            time.sleep(stalled[0])
            # The token in the query, or (as some clients send it) a form
            # body on the GET.
            token = parse_qs(url.query).get("token", [""])[0] or self.params().get("token", "")
            with lock:
                r = receipts.get(parts[2][:-5])
                if r is None or token != r["token"]:
                    return self.answer(400, {"status": 0, "errors": ["receipt not found"]})
                body = {k: v for k, v in r.items() if k not in ("cancelled", "token")}
                body.update(status=1, request=secrets.token_hex(8), last_delivered_at=int(time.time()),
                            expired=0, called_back=0, called_back_at=0)
            return self.answer(200, body)
        return self.answer(404, {"status": 0, "errors": ["not found"]})


def main():
    tokens.update(sys.argv[2:])
    server = ThreadingHTTPServer(("127.0.0.1", int(sys.argv[1])), Handler)
    server.daemon_threads = True
    print(f"listening {server.server_address[1]}", flush=True)
    server.serve_forever()


if __name__ == "__main__":
    main()
