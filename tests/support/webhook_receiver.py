#!/usr/bin/env python3
"""A webhook receiver for nuni's tests that verifies every request with the
`standardwebhooks` package (an implementation independent of nuni's).

Usage: webhook_receiver.py PORT SECRET
Prints "listening PORT" once, then one JSON line per request:
  {"ok": true, "id": ..., "timestamp": ..., "body": ...}
or {"ok": false, "error": ...}. Answers 204 when the signature verifies,
400 otherwise.
"""
import json
import sys
from http.server import BaseHTTPRequestHandler, HTTPServer

from standardwebhooks.webhooks import Webhook, WebhookVerificationError


def main() -> None:
    port, secret = int(sys.argv[1]), sys.argv[2]
    hook = Webhook(secret)

    class Handler(BaseHTTPRequestHandler):
        def do_POST(self) -> None:  # noqa: N802 (http.server's naming)
            length = int(self.headers.get("content-length", "0"))
            body = self.rfile.read(length)
            headers = {k.lower(): v for k, v in self.headers.items()}
            try:
                hook.verify(body, headers)
                line = {
                    "ok": True,
                    "id": headers.get("webhook-id"),
                    "timestamp": headers.get("webhook-timestamp"),
                    "body": body.decode(),
                }
                status = 204
            except WebhookVerificationError as e:
                line, status = {"ok": False, "error": str(e)}, 400
            print(json.dumps(line), flush=True)
            self.send_response(status)
            self.send_header("content-length", "0")
            self.end_headers()

        def log_message(self, *args) -> None:
            pass

    server = HTTPServer(("127.0.0.1", port), Handler)
    print(f"listening {server.server_address[1]}", flush=True)
    server.serve_forever()


if __name__ == "__main__":
    main()
