#!/usr/bin/env python3
"""An ntfy server for nuni's tests, written from ntfy's public API
documentation (docs.ntfy.sh: publish, subscribe, action buttons): publish
by POST or PUT to /TOPIC (Title, Priority, Tags, Actions headers) or as
JSON to the root URL ({"topic", "message", "title", "priority", "tags",
"actions"}), and
subscribe with GET /TOPIC/json (newline-delimited JSON: an "open" event,
then messages, and keepalives; `since=` all, a duration like 1h, a unix
time or a message id; `poll=1` returns what is cached and ends).
Checked against the python-ntfy client in tests/support/ntfy_phone.py.

Usage: ntfy_server.py PORT   (0: any) -- prints "listening PORT".
"""
import json
import re
import secrets
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import parse_qs, urlparse

PRIORITIES = {"min": 1, "low": 2, "default": 3, "high": 4, "urgent": 5, "max": 5}
KEEPALIVE_S = 2.0

topics = {}
changed = threading.Condition()


def split_outside_quotes(text, sep):
    parts, cur, quote = [], "", None
    for ch in text:
        if quote:
            cur += ch
            if ch == quote:
                quote = None
        elif ch in "'\"" and cur.strip() == "" or (ch in "'\"" and cur.endswith("=")):
            quote = ch
            cur += ch
        elif ch == sep:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    parts.append(cur)
    return [p.strip() for p in parts if p.strip()]


def unquote(v):
    v = v.strip()
    if len(v) >= 2 and v[0] == v[-1] and v[0] in "'\"":
        return v[1:-1]
    return v


def parse_actions(header):
    """The short "Actions" header format: actions separated by ";", fields
    by ","; the action type, the label, the URL, then key=value pairs."""
    out = []
    for a in split_outside_quotes(header, ";"):
        fields = split_outside_quotes(a, ",")
        action = {"id": secrets.token_hex(5)}
        # Each field is key=value, or the next of action, label, url.
        positional = ["action", "label", "url"]
        for f in fields:
            m = re.match(r"^([A-Za-z0-9_.]+)=(.*)$", f)
            if m and m.group(1) in ("action", "label", "url", "method", "body", "clear") or (m and m.group(1).startswith("headers.")):
                key, val = m.group(1), unquote(m.group(2))
                if key == "clear":
                    val = val.lower() == "true"
                action[key] = val
                if key in positional:
                    positional.remove(key)
            elif positional:
                action[positional.pop(0)] = unquote(f)
        if action.get("action") == "http":
            action.setdefault("method", "POST")
        out.append(action)
    return out


def since_filter(msgs, since):
    if since is None:
        return []
    if since == "all":
        return list(msgs)
    m = re.match(r"^(\d+)([smhd])$", since)
    if m:
        cut = time.time() - int(m.group(1)) * {"s": 1, "m": 60, "h": 3600, "d": 86400}[m.group(2)]
        return [x for x in msgs if x["time"] >= cut]
    if since.isdigit():
        return [x for x in msgs if x["time"] >= int(since)]
    ids = [x["id"] for x in msgs]
    return list(msgs[ids.index(since) + 1:]) if since in ids else list(msgs)


class Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"

    def log_message(self, *args):
        pass

    def publish_json(self, raw):
        """Publishing as JSON: a POST to the root URL, the topic in the body."""
        try:
            p = json.loads(raw)
        except ValueError:
            return self.answer(400, {"code": 40001, "http": 400, "error": "invalid request: request body must be message JSON"})
        if not isinstance(p, dict) or not p.get("topic"):
            return self.answer(400, {"code": 40009, "http": 400, "error": "invalid request: topic invalid"})
        msg = {"id": secrets.token_hex(6), "time": int(time.time()), "event": "message",
               "topic": p["topic"], "message": p.get("message", "triggered")}
        if p.get("title"):
            msg["title"] = p["title"]
        if "priority" in p:
            msg["priority"] = int(p["priority"])
        if p.get("tags"):
            msg["tags"] = list(p["tags"])
        if p.get("actions"):
            actions = []
            for a in p["actions"]:
                a = dict(a, id=secrets.token_hex(5))
                if a.get("action") == "http":
                    a.setdefault("method", "POST")
                actions.append(a)
            msg["actions"] = actions
        return self.store(msg)

    def answer(self, status, obj):
        data = json.dumps(obj).encode()
        self.send_response(status)
        self.send_header("content-type", "application/json")
        self.send_header("content-length", str(len(data)))
        self.end_headers()
        self.wfile.write(data)

    def store(self, msg):
        if self.headers.get("Authorization"):
            msg["authorization"] = self.headers["Authorization"]
        with changed:
            topics.setdefault(msg["topic"], []).append(msg)
            changed.notify_all()
        self.answer(200, msg)

    def publish(self):
        topic = urlparse(self.path).path.strip("/")
        length = int(self.headers.get("content-length", "0"))
        raw = self.rfile.read(length)
        if topic == "":
            return self.publish_json(raw.decode())
        body = raw.decode()
        msg = {"id": secrets.token_hex(6), "time": int(time.time()), "event": "message", "topic": topic, "message": body}
        if self.headers.get("Title"):
            msg["title"] = self.headers["Title"]
        p = self.headers.get("Priority")
        if p:
            msg["priority"] = int(p) if p.isdigit() else PRIORITIES.get(p.lower(), 3)
        if self.headers.get("Tags"):
            msg["tags"] = [t.strip() for t in self.headers["Tags"].split(",")]
        if self.headers.get("Actions"):
            msg["actions"] = parse_actions(self.headers["Actions"])
        self.store(msg)

    do_POST = publish
    do_PUT = publish

    def line(self, obj):
        data = (json.dumps(obj) + "\n").encode()
        self.wfile.write(b"%x\r\n%s\r\n" % (len(data), data))
        self.wfile.flush()

    def do_GET(self):
        url = urlparse(self.path)
        if not url.path.endswith("/json"):
            self.send_response(404)
            self.send_header("content-length", "0")
            self.end_headers()
            return
        topic = url.path[: -len("/json")].strip("/")
        q = parse_qs(url.query)
        since = q.get("since", [None])[0]
        poll = q.get("poll", ["0"])[0] in ("1", "true")
        self.send_response(200)
        self.send_header("content-type", "application/x-ndjson; charset=utf-8")
        self.send_header("transfer-encoding", "chunked")
        self.end_headers()
        try:
            with changed:
                msgs = topics.setdefault(topic, [])
                cached = since_filter(msgs, since if since is not None or not poll else "all")
                seen = len(msgs)
            if not poll:
                self.line({"id": secrets.token_hex(6), "time": int(time.time()), "event": "open", "topic": topic})
            for m in cached:
                self.line(m)
            if poll:
                self.wfile.write(b"0\r\n\r\n")
                return
            while True:
                with changed:
                    changed.wait(KEEPALIVE_S)
                    new = topics[topic][seen:]
                    seen = len(topics[topic])
                for m in new:
                    self.line(m)
                if not new:
                    self.line({"id": secrets.token_hex(6), "time": int(time.time()), "event": "keepalive", "topic": topic})
        except (BrokenPipeError, ConnectionResetError):
            return


def main():
    server = ThreadingHTTPServer(("127.0.0.1", int(sys.argv[1])), Handler)
    server.daemon_threads = True
    print(f"listening {server.server_address[1]}", flush=True)
    server.serve_forever()


if __name__ == "__main__":
    main()
