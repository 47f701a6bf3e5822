#!/usr/bin/python3
"""An RTSP server for nuni's tests: GStreamer's RTSP server (Debian's
gir1.2-gst-rtsp-server-1.0) serving an H.264 MP4 on 127.0.0.1, and with
--audio the camera's second track beside it: G.711 A-law at 8 kHz
(PCMA/8000, the Tapo C220's) from a live source the test drives.

Usage: rtsp_server.py [--audio [--no-video]] FILE PORT [MOUNT] [USER PASSWORD]
PORT 0 picks a free port. Prints "listening PORT" once ready, then runs
until killed. Run it with Debian's /usr/bin/python3 (it has `gi`).

With --audio the track is room silence until a line "play FILE.raw"
arrives on stdin (16-bit mono 8 kHz samples, little-endian): those samples
go out next, at real time, then silence again, and the server prints
"played FILE END" with END the wall-clock time (Unix seconds) at which the
file's last sample was handed to the encoder.
"""
import struct
import sys
import threading
import time

import gi

gi.require_version("Gst", "1.0")
gi.require_version("GstRtspServer", "1.0")
from gi.repository import GLib, Gst, GstRtspServer  # noqa: E402

RATE = 8000
BLOCK = 160  # 20 ms, as a camera sends them


class Audio:
    def __init__(self):
        self.lock = threading.Lock()
        self.queue = []  # [name, bytes left]

    def play(self, name, data):
        with self.lock:
            self.queue.append([name, data])

    def next_block(self):
        """20 ms of the file being played, or of silence."""
        with self.lock:
            if self.queue:
                name, data = self.queue[0]
                block, rest = data[: BLOCK * 2], data[BLOCK * 2:]
                self.queue[0][1] = rest
                if not rest:
                    self.queue.pop(0)
                    print(f"played {name} {time.time():.3f}", flush=True)
                return block + b"\0" * (BLOCK * 2 - len(block))
        return b"\0" * (BLOCK * 2)


AUDIO = Audio()


def alaw(pcm16):
    """G.711 A-law with the reference (Sun) algorithm, so a test knows
    exactly what went out."""
    out = bytearray()
    for (x,) in struct.iter_unpack("<h", pcm16):
        v = x >> 3
        mask = 0xD5 if v >= 0 else 0x55
        if v < 0:
            v = -v - 1
        seg = next((i for i, end in enumerate((0x1F, 0x3F, 0x7F, 0xFF, 0x1FF, 0x3FF, 0x7FF, 0xFFF)) if v <= end), 8)
        a = 0x7F if seg >= 8 else (seg << 4) | ((v >> (1 if seg < 2 else seg)) & 0x0F)
        out.append(a ^ mask)
    return bytes(out)


def feed(src):
    """Pushes 20 ms blocks at real time for as long as the client plays."""
    t0 = time.monotonic()
    n = 0
    while True:
        due = t0 + n * BLOCK / RATE
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        buf = Gst.Buffer.new_wrapped(alaw(AUDIO.next_block()))
        if src.emit("push-buffer", buf) != Gst.FlowReturn.OK:
            return
        n += 1


def configure(_factory, media):
    src = media.get_element().get_by_name("mic")
    threading.Thread(target=feed, args=(src,), daemon=True).start()


def commands():
    for line in sys.stdin:
        parts = line.split()
        if len(parts) == 2 and parts[0] == "play":
            with open(parts[1], "rb") as f:
                AUDIO.play(parts[1], f.read())


def main() -> None:
    args = sys.argv[1:]
    audio = bool(args) and args[0] == "--audio"
    if audio:
        args = args[1:]
    # --no-video (after --audio): the microphone's track alone, as a
    # stream path that carries no picture.
    video = not (bool(args) and args[0] == "--no-video")
    if not video:
        args = args[1:]
    path, port = args[0], args[1]
    mount = args[2] if len(args) > 2 else "/stream2"
    user, password = (args[3], args[4]) if len(args) > 4 else (None, None)
    Gst.init(None)
    server = GstRtspServer.RTSPServer()
    server.set_address("127.0.0.1")
    server.set_service(port)
    factory = GstRtspServer.RTSPMediaFactory()
    launch = (
        f"filesrc location={path} ! qtdemux ! h264parse config-interval=-1 "
        "! rtph264pay name=pay0 pt=96"
    ) if video else ""
    if audio:
        launch += (
            " appsrc name=mic is-live=true do-timestamp=true format=time "
            f"caps=audio/x-alaw,rate={RATE},channels=1 "
            f"! rtppcmapay name=pay{1 if video else 0} pt=8"
        )
        factory.connect("media-configure", configure)
        threading.Thread(target=commands, daemon=True).start()
    factory.set_launch(f"( {launch} )")
    factory.set_shared(True)
    if user is not None:
        auth = GstRtspServer.RTSPAuth()
        token = GstRtspServer.RTSPToken()
        token.set_string("media.factory.role", "user")
        auth.add_basic(GstRtspServer.RTSPAuth.make_basic(user, password), token)
        server.set_auth(auth)
        perms = GstRtspServer.RTSPPermissions()
        perms.add_permission_for_role("user", "media.factory.access", True)
        perms.add_permission_for_role("user", "media.factory.construct", True)
        factory.set_permissions(perms)
    server.get_mount_points().add_factory(mount, factory)
    server.attach(None)
    print(f"listening {server.get_bound_port()}", flush=True)
    GLib.MainLoop().run()


if __name__ == "__main__":
    main()
