#!/usr/bin/env python3
"""A webhook receiver for nuni's tests that verifies every request with the
`standardwebhooks` package (an implementation independent of nuni's).

Usage: webhook_receiver.py PORT SECRET [MODE_FILE]
Prints "listening PORT" once, then one JSON line per request:
  {"ok": true, "id": ..., "timestamp": ..., "body": ..., "status": ...}
or {"ok": false, "error": ..., "status": 400}. Answers 204 when the
signature verifies, 400 otherwise.

With MODE_FILE (the soak's faults), each request first reads it: "ok"
(or no file) answers as above; "500" answers a verified request with 500;
"hang" holds the request until the mode changes, then answers 503 (the
client has long given up by then).
"""
import json
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

from standardwebhooks.webhooks import Webhook, WebhookVerificationError


def mode(path):
    if path is None:
        return "ok"
    try:
        with open(path) as f:
            return f.read().strip() or "ok"
    except OSError:
        return "ok"


def main() -> None:
    port, secret = int(sys.argv[1]), sys.argv[2]
    mode_file = sys.argv[3] if len(sys.argv) > 3 else None
    hook = Webhook(secret)
    # One line at a time: requests are handled on threads, and lines
    # written at once would interleave.
    out = threading.Lock()

    class Handler(BaseHTTPRequestHandler):
        def do_POST(self) -> None:  # noqa: N802 (http.server's naming)
            length = int(self.headers.get("content-length", "0"))
            body = self.rfile.read(length)
            headers = {k.lower(): v for k, v in self.headers.items()}
            now = mode(mode_file)
            if now == "hang":
                while mode(mode_file) == "hang":
                    time.sleep(0.1)
            try:
                hook.verify(body, headers)
                status = {"ok": 204, "500": 500, "hang": 503}.get(now, 204)
                line = {
                    "ok": True,
                    "id": headers.get("webhook-id"),
                    "timestamp": headers.get("webhook-timestamp"),
                    "body": body.decode(),
                    "status": status,
                }
            except WebhookVerificationError as e:
                status = 400
                line = {"ok": False, "error": str(e), "status": status}
            with out:
                print(json.dumps(line), flush=True)
            try:
                self.send_response(status)
                self.send_header("content-length", "0")
                self.end_headers()
            except OSError:
                pass  # the client gave up (a timeout it was meant to hit)

        def log_message(self, *args) -> None:
            pass

    ThreadingHTTPServer.allow_reuse_address = True
    server = ThreadingHTTPServer(("127.0.0.1", port), Handler)
    server.daemon_threads = True
    print(f"listening {server.server_address[1]}", flush=True)
    server.serve_forever()


if __name__ == "__main__":
    main()
