#!/usr/bin/env python3
"""Writes the pose-decode reference fixtures from Ultralytics' own pipeline.

For each of four real images it saves the pixels exactly as OpenCV decoded
them (PNG, lossless, so the Rust test starts from identical pixels) and
what `ultralytics` predicts on them with the same ONNX model: boxes,
scores and keypoints in image pixels. The Rust test (tests/perception/pose_reference.rs)
must match every box and keypoint within 2 px, with no Python at test time.

Needs (developer machines only, not CI): a venv with ultralytics,
onnxruntime, opencv-python and scikit-image, and Debian's opencv-doc.
    python scripts/pose-reference.py MODEL.onnx tests/fixtures/pose
"""
import json
import sys
from pathlib import Path

import cv2
import numpy as np
from skimage import data
from ultralytics import YOLO

CONF, IOU = 0.25, 0.7
OPENCV_DATA = Path("/usr/share/doc/opencv-doc/examples/data")


def images():
    yield "astronaut", cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR)
    yield "messi5", cv2.imread(str(OPENCV_DATA / "messi5.jpg"))
    yield "basketball1", cv2.imread(str(OPENCV_DATA / "basketball1.png"))
    cap = cv2.VideoCapture(str(OPENCV_DATA / "vtest.avi"))
    cap.set(cv2.CAP_PROP_POS_FRAMES, 510)  # a frame with five people
    ok, frame = cap.read()
    assert ok, "cannot read vtest.avi"
    yield "vtest-510", frame


def main() -> None:
    model_path, out = Path(sys.argv[1]), Path(sys.argv[2])
    out.mkdir(parents=True, exist_ok=True)
    model = YOLO(str(model_path), task="pose")
    entries = []
    for name, bgr in images():
        assert bgr is not None, name
        cv2.imwrite(str(out / f"{name}.png"), bgr)
        # Read back what was written, so the reference sees the very pixels
        # the Rust test will read.
        bgr = cv2.imread(str(out / f"{name}.png"))
        r = model.predict(bgr, conf=CONF, iou=IOU, verbose=False)[0]
        persons = []
        for box, score, kps in zip(
            r.boxes.xyxy.cpu().numpy(), r.boxes.conf.cpu().numpy(), r.keypoints.data.cpu().numpy()
        ):
            persons.append(
                {
                    "bbox": [round(float(v), 3) for v in box],
                    "score": round(float(score), 5),
                    "keypoints": [[round(float(x), 3), round(float(y), 3), round(float(c), 5)] for x, y, c in kps],
                }
            )
        h, w = bgr.shape[:2]
        entries.append({"file": f"{name}.png", "width": w, "height": h, "persons": persons})
        print(f"{name}: {w}x{h}, {len(persons)} people", file=sys.stderr)
    meta = {"model": model_path.name, "conf": CONF, "iou": IOU, "images": entries}
    (out / "expected.json").write_text(json.dumps(meta, indent=1) + "\n")


if __name__ == "__main__":
    main()
