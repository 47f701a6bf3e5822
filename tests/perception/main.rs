//! Perception and its input: FFmpeg ingest against a real RTSP server, the
//! real pose model on real images, the cue rules on synthetic poses, the
//! perception thread in the daemon, `nuni eval` and `nuni annotate`.

mod annotate;
mod closer_look;
#[path = "../common/mod.rs"]
mod common;
mod eval;
mod perception_rules;
mod perception_run;
mod person_down;
mod pose_reference;
mod rgb;
mod skeleton_onnx;
mod source;
