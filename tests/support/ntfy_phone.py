#!/usr/bin/env python3
"""A contact's phone, with the python-ntfy client (an implementation
independent of nuni's and of the test server): reads the messages cached on
a topic and prints them, one JSON line each; with --tap, performs the http
action ("I'm on my way") of the newest message that has one, as the ntfy
app does when the button is pressed; with --send, publishes a message with
an http action through the client (checking the server's parser).

    ntfy_phone.py SERVER TOPIC [--tap | --send TEXT ACTION_URL]
"""
import json
import sys

import requests
from python_ntfy import NtfyClient
from python_ntfy._send_functions import HttpAction


def main():
    server, topic = sys.argv[1], sys.argv[2]
    client = NtfyClient(topic=topic, server=server)
    if len(sys.argv) > 3 and sys.argv[3] == "--send":
        action = HttpAction(label="I'm on my way", url=sys.argv[5], method="POST", body="hello", clear=True)
        client.send(message=sys.argv[4], title="from python-ntfy", actions=[action])
    messages = client.get_cached_messages()
    for m in messages:
        print(json.dumps(m), flush=True)
    if len(sys.argv) > 3 and sys.argv[3] == "--tap":
        with_button = [m for m in messages if any(a.get("action") == "http" for a in m.get("actions", []))]
        a = next(a for a in with_button[-1]["actions"] if a["action"] == "http")
        r = requests.request(a.get("method", "POST"), a["url"], data=a.get("body", "").encode(), timeout=10)
        print(json.dumps({"tapped": a["url"], "status": r.status_code}), flush=True)


if __name__ == "__main__":
    main()
