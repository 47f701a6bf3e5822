//! The pose-centric perception path (SPEC §3, paper §II-A): YOLO-pose on
//! ONNX Runtime, the main person's track, gesture rules, the skeleton
//! classifier, collapse geometry and debounce, turning frames into
//! confirmed cues for the controller.

pub mod budget;
pub mod build;
pub mod classifier;
pub mod clip;
pub(crate) mod closer;
pub mod counters;
pub mod down;
pub mod extract;
pub(crate) mod frames;
pub(crate) mod lost;
pub mod observer;
pub(crate) mod others;
pub mod pipeline;
pub mod pose;
pub mod rgb;
pub(crate) mod rules;
pub mod track;
pub(crate) mod watch;
pub(crate) mod worker;
pub mod yolo;
