#!/usr/bin/env python3
"""Acknowledges a nuni alert the way a receiver that can call back would:
a Standard Webhooks request signed with the `standardwebhooks` package (an
implementation independent of nuni's).

Usage: ack_callback.py URL SECRET WEBHOOK_ID BODY [AGE_S]
AGE_S makes the timestamp that many seconds old (a stale request).
Prints one JSON line: {"status": ..., "body": ...}.
"""
import datetime
import json
import sys
import urllib.error
import urllib.request

from standardwebhooks.webhooks import Webhook


def main() -> None:
    url, secret, msg_id, body = sys.argv[1:5]
    age = float(sys.argv[5]) if len(sys.argv) > 5 else 0.0
    ts = datetime.datetime.now(tz=datetime.timezone.utc) - datetime.timedelta(seconds=age)
    signature = Webhook(secret).sign(msg_id, ts, body)
    req = urllib.request.Request(
        url,
        data=body.encode(),
        method="POST",
        headers={
            "content-type": "application/json",
            "webhook-id": msg_id,
            "webhook-timestamp": str(int(ts.timestamp())),
            "webhook-signature": signature,
        },
    )
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            print(json.dumps({"status": r.status, "body": r.read().decode()}))
    except urllib.error.HTTPError as e:
        print(json.dumps({"status": e.code, "body": e.read().decode()}))


if __name__ == "__main__":
    main()
