#!/usr/bin/env python3
"""Checks tests/support/pushover_server.py with the pushover-complete
client (an implementation independent of nuni's and of the server): an
emergency message, its receipt before and after it is acknowledged, and
its cancellation. Prints one JSON line with what the client got.

    pushover_check.py BASE_URL TOKEN USER
"""
import json
import sys

import requests
import pushover_complete.pushover_api as api


def main():
    base, token, user = sys.argv[1:4]
    api.PUSHOVER_API_URL = base.rstrip("/") + "/1/"
    client = api.PushoverAPI(token)
    sent = client.send_message(user, "check", title="check", priority=2, retry=30, expire=600)
    before = client.check_receipt(sent["receipt"])
    requests.post(f"{base}/test/ack/{sent['receipt']}?user={user}", timeout=5)
    after = client.check_receipt(sent["receipt"])
    cancelled = client.cancel_receipt(sent["receipt"])
    print(json.dumps({"sent": sent, "before": before, "after": after, "cancelled": cancelled}))


if __name__ == "__main__":
    main()
