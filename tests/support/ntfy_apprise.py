#!/usr/bin/env python3
"""Publishes one message through Apprise's ntfy plugin, which uses ntfy's
JSON publishing (a POST to the server's root with the topic in the body):
checks the test ntfy server's JSON side against a client independent of
nuni's.

    ntfy_apprise.py HOST:PORT TOPIC TITLE BODY   -- prints {"ok": true|false}
"""
import json
import sys

import apprise


def main():
    host, topic, title, body = sys.argv[1:5]
    a = apprise.Apprise()
    a.add(f"ntfy://{host}/{topic}?mode=private")
    print(json.dumps({"ok": bool(a.notify(title=title, body=body))}), flush=True)


if __name__ == "__main__":
    main()
