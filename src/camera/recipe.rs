//! Table IV as PTZ recipes: each behaviour's steps, and the poses and
//! amplitudes they move by (`[camera]`), with the follow loop's and the
//! sweep's settings beside them.

use super::follow::{FollowSettings, SweepSettings};
use crate::backoff::Backoff;
use crate::config::Camera as CameraConfig;
use crate::controller::Behaviour;
use std::time::Duration;

/// What the executor moves by, from `[camera]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Recipes {
    pub home: String,
    pub wall: String,
    pub nod: f64,
    pub double_take: f64,
    pub lean: f64,
    pub pause: Duration,
    pub reassure_every: Duration,
    pub retry: Backoff,
    pub follow: FollowSettings,
    pub sweep: SweepSettings,
}

impl Recipes {
    pub fn from_config(c: &CameraConfig) -> Recipes {
        Recipes {
            home: c.home_preset.clone(),
            wall: c.wall_preset.clone(),
            nod: c.nod_deg,
            double_take: c.double_take_deg,
            lean: c.lean_deg,
            pause: Duration::from_secs_f64(c.step_pause_s),
            reassure_every: Duration::from_secs_f64(c.reassure_every_s),
            retry: Backoff {
                initial: Duration::from_secs_f64(c.retry_initial_s),
                max: Duration::from_secs_f64(c.retry_max_s),
            },
            follow: FollowSettings {
                on: c.follow,
                hfov_deg: c.hfov_deg,
                vfov_deg: c.vfov_deg,
                dead_band: c.follow_dead_band,
                gain: c.follow_gain,
                max_step_deg: c.follow_max_step_deg,
                min_interval: Duration::from_secs_f64(c.follow_min_interval_s),
                speed_deg_s: c.motor_speed_deg_s,
                settle: Duration::from_secs_f64(c.follow_settle_s),
                max_age: Duration::from_secs_f64(c.follow_max_age_s),
                pan_limit_deg: c.pan_limit_deg,
                tilt_limit_deg: c.tilt_limit_deg,
            },
            sweep: SweepSettings {
                on: c.sweep,
                after: Duration::from_secs_f64(c.sweep_after_s),
                range_deg: c.sweep_range_deg,
                step_deg: c.sweep_step_deg,
                step_every: Duration::from_secs_f64(c.sweep_step_s),
                pause: Duration::from_secs_f64(c.sweep_pause_s),
                hours: c.sweep_hours(),
            },
        }
    }
}

/// One step of a recipe. Offsets are tracked relative to the home preset.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    Home,
    Wall,
    /// Tilt forward to the lean-in pose (absolute, so repeats don't add up).
    Lean,
    /// Tilt down and back up by the nod amplitude.
    Nod,
    /// Pan away and back: the C220 has no roll, so this stands in for a
    /// head tilt.
    DoubleTake,
    Pause,
    Mask(bool),
}

/// Table IV as steps (the lid is the lens mask when fully shut, a no-op
/// otherwise).
pub fn recipe(b: Behaviour) -> &'static [Step] {
    use Step::*;
    match b {
        Behaviour::Ambient => &[Home],
        Behaviour::Attending => &[Nod, Pause, Lean],
        Behaviour::HesitateThenAsk => &[DoubleTake, Pause, Pause, Lean],
        Behaviour::Waiting => &[],
        Behaviour::StandDown => &[Nod, Pause, Home],
        Behaviour::Reassurance => &[Nod],
        Behaviour::Privacy => &[Wall, Pause, Mask(true)],
    }
}
