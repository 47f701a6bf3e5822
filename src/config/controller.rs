//! `[controller]` and `[prompts]`: the controller's timings (SPEC §5) and what it says.

use super::Validator;
use crate::controller::Timings;
use serde::{Deserialize, Serialize};

/// SPEC §5: the controller's timings, in seconds.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct Controller {
    pub ask_s: f64,
    pub wait_s: f64,
    pub standdown_s: f64,
    pub alert_cooldown_s: f64,
    pub attend_absent_s: f64,
    pub stay_timeout_s: f64,
    pub privacy_timeout_s: f64,
}

impl Default for Controller {
    fn default() -> Self {
        let t = Timings::default();
        Controller {
            ask_s: t.ask.as_secs_f64(),
            wait_s: t.wait.as_secs_f64(),
            standdown_s: t.standdown.as_secs_f64(),
            alert_cooldown_s: t.alert_cooldown.as_secs_f64(),
            attend_absent_s: t.attend_absent.as_secs_f64(),
            stay_timeout_s: t.stay_timeout.as_secs_f64(),
            privacy_timeout_s: t.privacy.as_secs_f64(),
        }
    }
}

impl Controller {
    /// Every range and rule of this section, as `KEY: PROBLEM`s.
    pub(super) fn check(&self, v: &mut Validator<'_>) {
        let c = self;
        v.seconds("controller.ask_s", c.ask_s, 60.0);
        v.seconds("controller.wait_s", c.wait_s, 600.0);
        v.seconds("controller.standdown_s", c.standdown_s, 60.0);
        v.range(
            "controller.alert_cooldown_s",
            c.alert_cooldown_s,
            0.0,
            86_400.0,
            "must be between 0 and 86400 seconds",
        );
        v.seconds("controller.attend_absent_s", c.attend_absent_s, 3_600.0);
        v.seconds("controller.stay_timeout_s", c.stay_timeout_s, 86_400.0);
        v.seconds(
            "controller.privacy_timeout_s",
            c.privacy_timeout_s,
            86_400.0,
        );
    }
}

/// `[prompts]`: what is said, shown across the room.
pub(super) fn check_prompts(p: &crate::controller::Prompts, v: &mut Validator<'_>) {
        for (key, text) in [
            ("prompts.ask1", &p.ask1),
            ("prompts.ask2", &p.ask2),
            ("prompts.standdown", &p.standdown),
            ("prompts.stay", &p.stay),
        ] {
            if text.trim().is_empty() {
                v.problem(key, "must not be empty");
            } else if text.chars().count() > 120 {
                v.problem(
                    key,
                    "must be at most 120 characters (it is read from across the room)",
                );
            }
        }
}
