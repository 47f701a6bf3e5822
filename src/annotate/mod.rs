//! `nuni annotate VIDEO --out OUT.mp4`: what nuni saw, drawn onto the
//! video. Every person's box and skeleton (the main person highlighted),
//! the confirmed cues and the controller's state as captions with their
//! clip times: the picture an installer looks at when a question came that
//! should not have, or did not come when it should.
//!
//! The poses are `nuni eval`'s (the same cache: a clip already evaluated is
//! not run through the model again) and the cues and states are a
//! [`ClipRun`] on the clip's clock, so the picture shows exactly what
//! `nuni eval` counted.

pub mod draw;
pub(crate) mod encode;

use crate::clip_run::{ClipRun, Step};
use crate::config::Config;
use crate::cue::Cue;
use crate::eval::keypoints::{KeypointsError, Origin, Poses};
use crate::onnx::RuntimeError;
use crate::perception::pipeline::Observed;
use crate::perception::pose::PoseFrame;
use draw::{Canvas, Rgb};
use encode::{EncodeError, H264Writer};
use std::path::PathBuf;
use std::time::Duration;

#[derive(Debug, thiserror::Error)]
pub enum AnnotateError {
    #[error(transparent)]
    Poses(#[from] KeypointsError),
    #[error(transparent)]
    Source(#[from] crate::source::SourceError),
    #[error(transparent)]
    Pipeline(#[from] RuntimeError),
    #[error(transparent)]
    Encode(#[from] EncodeError),
    #[error("{video}: decoded {decoded} frames but have poses for {poses} (a damaged file?)")]
    Mismatch {
        video: String,
        decoded: u64,
        poses: usize,
    },
    #[error("{0}: no video frames in it")]
    Empty(String),
    #[error("{path}: {message}", path = .path.display())]
    Write { path: PathBuf, message: String },
}

#[derive(Debug)]
pub struct Options {
    pub video: PathBuf,
    pub out: PathBuf,
    pub config: Config,
    /// Where poses are cached (shared with `nuni eval`); `None` keeps none.
    pub cache: Option<PathBuf>,
}

/// What was drawn.
#[derive(Debug)]
pub struct Summary {
    pub frames: u64,
    pub width: u32,
    pub height: u32,
    /// Confirmed cues and their clip times.
    pub cues: Vec<(f64, Cue)>,
    /// When the controller first asked.
    pub asked_at: Option<f64>,
    pub poses_from: Origin,
}

const MAIN: Rgb = [255, 190, 0];
const OTHER: Rgb = [80, 160, 255];
const UNSURE: Rgb = [110, 110, 130];
const CAPTION: Rgb = [235, 235, 235];
const DISTRESS: Rgb = [255, 96, 80];
const GESTURE: Rgb = [110, 220, 120];
/// Footprints: where people stood, the floor the person-down rule knows.
const FLOOR: Rgb = [60, 230, 200];
/// Seconds a cue's caption stays up after it was confirmed.
const CUE_CAPTION_S: f64 = 4.0;

/// Writes the annotated video whole or not at all: it is made under a
/// temporary name beside `out` and renamed when complete.
pub fn run(opts: &Options) -> Result<Summary, AnnotateError> {
    let file = opts
        .out
        .file_name()
        .map_or("out".into(), |n| n.to_string_lossy());
    // The container is guessed from the extension, so the name keeps it.
    let tmp = opts
        .out
        .with_file_name(format!(".{file}.partial.{}", std::process::id()))
        .with_extension(opts.out.extension().unwrap_or_default());
    let result = annotate(opts, &tmp).and_then(|s| {
        std::fs::rename(&tmp, &opts.out).map_err(|e| AnnotateError::Write {
            path: opts.out.clone(),
            message: e.to_string(),
        })?;
        Ok(s)
    });
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

fn annotate(opts: &Options, out: &std::path::Path) -> Result<Summary, AnnotateError> {
    let name = opts.video.display().to_string();
    let (poses, origin) = Poses::new(&opts.config, opts.cache.clone()).of(&opts.video)?;
    let mut replay = ClipRun::new(
        &opts.config,
        crate::perception::build::pipeline(&opts.config, None)?,
    );
    let min_conf = opts.config.perception.keypoint_min_confidence as f32;

    let mut settings = crate::source::Settings::for_url(&name);
    settings.pace = false;
    // Every frame, in order: the same frames the poses were taken from.
    settings.lossless = true;
    let src = crate::source::Source::spawn(settings)?;
    let slot = src.frames();
    let mut writer: Option<H264Writer> = None;
    let mut s = Summary {
        frames: 0,
        width: 0,
        height: 0,
        cues: Vec::new(),
        asked_at: None,
        poses_from: origin,
    };
    let mut result = Ok(());
    let mut buf = Vec::new();
    while let Ok(frame) = slot.recv_blocking(Duration::from_secs(30)) {
        let Some(pf) = poses.get(s.frames as usize) else {
            s.frames += 1;
            continue;
        };
        s.frames += 1;
        let step = (|| {
            let mut asked = None;
            replay.push(pf, |step| match step {
                Step::Observed(Observed::Cue { t, cue, .. }) => s.cues.push((t, cue)),
                Step::Actions { t, actions, .. } => {
                    let ask = actions.iter().any(|a| {
                        matches!(
                            a,
                            crate::controller::Action::Transition {
                                to: crate::controller::State::Ask1,
                                ..
                            }
                        )
                    });
                    if ask && asked.is_none() {
                        asked = Some(t);
                    }
                }
                Step::Observed(_) => {}
            })?;
            s.asked_at = s.asked_at.or(asked);
            let w = match &mut writer {
                Some(w) => w,
                None => {
                    s.width = frame.width;
                    s.height = frame.height;
                    writer.insert(H264Writer::create(
                        out,
                        frame.width,
                        frame.height,
                        fps_of(&poses),
                    )?)
                }
            };
            buf.clear();
            buf.extend_from_slice(&frame.rgb);
            let mut c = Canvas {
                rgb: &mut buf,
                width: frame.width,
                height: frame.height,
            };
            paint(&mut c, pf, &replay, &s.cues, min_conf);
            w.write(&buf, pf.t)?;
            Ok::<(), AnnotateError>(())
        })();
        if let Err(e) = step {
            result = Err(e);
            break;
        }
    }
    drop(slot);
    let joined = src.join();
    result?;
    joined?;
    if s.frames as usize != poses.len() {
        return Err(AnnotateError::Mismatch {
            video: name,
            decoded: s.frames,
            poses: poses.len(),
        });
    }
    writer.ok_or(AnnotateError::Empty(name))?.finish()?;
    Ok(s)
}

/// The clip's frame rate from its times (for the encoder's rate control).
fn fps_of(frames: &[PoseFrame]) -> u32 {
    match (frames.first(), frames.last()) {
        (Some(a), Some(b)) if b.t > a.t && frames.len() > 1 => {
            ((frames.len() - 1) as f64 / (b.t - a.t))
                .round()
                .clamp(1.0, 240.0) as u32
        }
        _ => 15,
    }
}

/// One frame's overlay: everyone else thin, the main person thick and in
/// amber, then the captions.
fn paint(c: &mut Canvas<'_>, f: &PoseFrame, replay: &ClipRun, cues: &[(f64, Cue)], min_conf: f32) {
    let unit = (c.height as i64 / 240).max(1);
    let main = replay.main_person();
    let sure = crate::perception::track::TrackerConfig::default().min_score;
    for p in &f.persons {
        if main.is_some_and(|m| m.bbox == p.bbox) {
            continue;
        }
        // Detections too unsure to be anyone new (they only continue a
        // person already followed) are drawn dim.
        c.person(
            p,
            min_conf,
            unit,
            if p.score >= sure { OTHER } else { UNSURE },
        );
    }
    if let Some(m) = main {
        c.person(m, min_conf, 2 * unit + 1, MAIN);
    }
    let pl = replay.pipeline();
    c.floor(pl.floor(), f.camera, pl.fov(), unit, FLOOR);
    let view = replay.view();
    let mut line = format!("{:6.2} s  {}", f.t, view.state);
    if pl.down() {
        line.push_str("  down");
    }
    if view.company {
        line.push_str("  company");
    }
    if let Some(p) = &view.prompt_text {
        line.push_str(&format!("  \"{p}\""));
    }
    let (x, mut y) = (unit * 4, unit * 4);
    y += c.text(x, y, unit, &line, CAPTION) + unit * 2;
    for (t, cue) in cues.iter().filter(|(t, _)| f.t - t <= CUE_CAPTION_S) {
        let colour = if cue.distress().is_some() {
            DISTRESS
        } else {
            GESTURE
        };
        y += c.text(x, y, unit, &format!("{} @ {t:.1} s", cue.as_str()), colour) + unit;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn painted(t: f64, cues: &[(f64, Cue)]) -> Vec<u8> {
        let cfg = Config::default();
        let replay = ClipRun::new(
            &cfg,
            crate::perception::build::pipeline(&cfg, None).unwrap(),
        );
        let mut rgb = vec![128; 320 * 240 * 3];
        let f = PoseFrame {
            t,
            width: 320,
            height: 240,
            persons: vec![],
            camera: None,
        };
        paint(
            &mut Canvas {
                rgb: &mut rgb,
                width: 320,
                height: 240,
            },
            &f,
            &replay,
            cues,
            0.35,
        );
        rgb
    }

    fn count(rgb: &[u8], c: Rgb) -> usize {
        rgb.chunks_exact(3).filter(|p| *p == c).count()
    }

    #[test]
    fn a_cue_is_captioned_in_its_colour_for_a_few_seconds() {
        let cues = [(1.0, Cue::PossibleCollapse), (1.5, Cue::Waving)];
        let soon = painted(2.0, &cues);
        assert!(count(&soon, DISTRESS) > 50);
        assert!(count(&soon, GESTURE) > 50);
        assert!(count(&soon, CAPTION) > 50, "the time and state line");
        let later = painted(1.5 + CUE_CAPTION_S + 0.5, &cues);
        assert_eq!(count(&later, DISTRESS), 0);
        assert_eq!(count(&later, GESTURE), 0);
    }

    #[test]
    fn the_floor_is_drawn_under_where_people_stood() {
        let cfg = Config::default();
        let mut replay = ClipRun::new(
            &cfg,
            crate::perception::build::pipeline(&cfg, None).unwrap(),
        );
        // The demo's person, standing in a 640x360 frame, feet at y 220.
        let standing = PoseFrame {
            t: 0.0,
            width: 640,
            height: 360,
            persons: vec![crate::demo::pose(320.0, 0.0, 0.0)],
            camera: None,
        };
        let feet = standing.persons[0].bbox[3];
        for i in 0..5 {
            let f = PoseFrame {
                t: f64::from(i) / 15.0,
                ..standing.clone()
            };
            replay.push(&f, |_| {}).unwrap();
        }
        let mut rgb = vec![0; 640 * 360 * 3];
        let mut c = Canvas {
            rgb: &mut rgb,
            width: 640,
            height: 360,
        };
        paint(&mut c, &standing, &replay, &[], 0.35);
        let at = |x: usize, y: usize| &rgb[(y * 640 + x) * 3..(y * 640 + x) * 3 + 3];
        let y = feet.round() as usize;
        let drawn = (y.saturating_sub(2)..=y + 2).any(|y| at(320, y) == FLOOR);
        assert!(drawn, "no floor line at the feet (y {y})");
        // Nowhere else: nothing of that colour far from the feet.
        assert!((0..100).all(|y| at(320, y) != FLOOR));
    }
}
