#!/usr/bin/env python3
"""Ultralytics' own pipeline on a video with the same ONNX model, for the
side-by-side in benches/pose.rs. Prints one JSON line:
{"frames": N, "seconds": S, "fps": F, "peak_rss_mb": M, "cpu_percent": C}
"""
import json
import resource
import sys
import time

from ultralytics import YOLO

model, video = sys.argv[1], sys.argv[2]
m = YOLO(model, task="pose")
t0, c0 = time.time(), time.process_time()
n = 0
for _ in m.predict(source=video, stream=True, verbose=False, conf=0.25, iou=0.7):
    n += 1
dt, cpu = time.time() - t0, time.process_time() - c0
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"frames": n, "seconds": dt, "fps": n / dt, "peak_rss_mb": rss, "cpu_percent": 100 * cpu / dt}))
