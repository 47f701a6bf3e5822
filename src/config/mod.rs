//! The TOML configuration: typed, unknown keys rejected, every value range
//! checked, and every error reported as `FILE:LINE: KEY = VALUE: PROBLEM`
//! so an installer can fix the file without reading code.
//!
//! The top-level `config.toml` of the repository is the documented default;
//! a test keeps it identical to [`Config::default`].

mod locate;
pub mod secret;

use crate::controller::{ControllerConfig, Prompts, Timings};
use locate::SpanIndex;
use secret::{Secret, SecretSource};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// `sysexits.h` EX_CONFIG: what systemd and installers expect for "your
/// configuration is wrong", distinct from a crash.
pub const EXIT_CONFIG: i32 = 78;

#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    pub daemon: Daemon,
    pub source: Source,
    pub perception: Perception,
    pub inference: Inference,
    pub rgb: Rgb,
    pub controller: Controller,
    pub prompts: Prompts,
    pub camera: Camera,
    pub api: Api,
    pub display: Display,
    pub alerts: Alerts,
}

/// The bedside display's voice.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct Display {
    pub speech: bool,
    pub speech_command: Vec<String>,
}

impl Default for Display {
    fn default() -> Self {
        Display {
            speech: false,
            speech_command: vec![
                "espeak-ng".into(),
                "-v".into(),
                "en".into(),
                "-s".into(),
                "140".into(),
            ],
        }
    }
}

/// Identity and storage of this device.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct Daemon {
    /// Empty: `$STATE_DIRECTORY` (set by systemd) or `/var/lib/nuni`.
    pub state_dir: String,
    pub device_name: String,
    pub room: String,
}

impl Default for Daemon {
    fn default() -> Self {
        Daemon {
            state_dir: String::new(),
            device_name: "nuni".into(),
            room: "bedroom".into(),
        }
    }
}

impl Daemon {
    pub fn state_dir(&self) -> PathBuf {
        if !self.state_dir.is_empty() {
            return PathBuf::from(&self.state_dir);
        }
        // systemd may pass several colon-separated directories; ours is first.
        match std::env::var("STATE_DIRECTORY") {
            Ok(dirs) if !dirs.is_empty() => PathBuf::from(dirs.split(':').next().unwrap_or(&dirs)),
            _ => PathBuf::from("/var/lib/nuni"),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum RtspTransport {
    #[default]
    Tcp,
    Udp,
}

/// The camera stream (or file) perception watches.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct Source {
    pub url: String,
    pub password: Option<SecretSource>,
    pub transport: RtspTransport,
    pub io_timeout_s: f64,
    pub watchdog_s: f64,
    pub max_width: u32,
    pub max_height: u32,
    pub pace: bool,
    pub decode_threads: u32,
    pub reconnect_initial_s: f64,
    pub reconnect_max_s: f64,
    pub healthy_after_s: f64,
}

impl Default for Source {
    fn default() -> Self {
        Source {
            url: String::new(),
            password: None,
            transport: RtspTransport::Tcp,
            io_timeout_s: 5.0,
            watchdog_s: 5.0,
            max_width: 0,
            max_height: 0,
            pace: true,
            decode_threads: 1,
            reconnect_initial_s: 0.5,
            // A LAN camera that comes back is streaming again within 2 s
            // (refusals back off further, see `source::Cause::passing`).
            reconnect_max_s: 1.0,
            healthy_after_s: 30.0,
        }
    }
}

/// SPEC §3: the pose path's thresholds.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct Perception {
    pub keypoint_min_confidence: f64,
    pub window_frames: u32,
    pub collapse_aspect_ratio: f64,
    pub collapse_upright_ratio: f64,
    pub collapse_window_s: f64,
    pub collapse_hip_drop_share: f64,
    pub collapse_hip_drop_min_ratio: f64,
    pub down_s: f64,
    pub down_stand_ratio: f64,
    pub down_low_height: f64,
    pub down_floor_margin: f64,
    pub down_rest_drop: f64,
    pub palm_hold_s: f64,
    pub palm_head_clearance: f64,
    pub company_snooze: bool,
    pub company_after_s: f64,
    pub confirm_skeleton_cues: u32,
    pub confirm_gestures_collapse: u32,
    pub skeleton_model: String,
    pub skeleton_labels: Vec<String>,
    pub skeleton_min_prob: f64,
}

impl Default for Perception {
    fn default() -> Self {
        Perception {
            keypoint_min_confidence: 0.35,
            window_frames: 48,
            collapse_aspect_ratio: 1.35,
            collapse_upright_ratio: 0.5,
            collapse_window_s: 4.0,
            collapse_hip_drop_share: 0.6,
            collapse_hip_drop_min_ratio: 0.8,
            down_s: 4.0,
            down_stand_ratio: 0.7,
            down_low_height: 0.6,
            down_floor_margin: 0.2,
            down_rest_drop: 0.25,
            palm_hold_s: 1.0,
            palm_head_clearance: 0.85,
            company_snooze: true,
            company_after_s: 3.0,
            confirm_skeleton_cues: 5,
            confirm_gestures_collapse: 2,
            skeleton_model: String::new(),
            skeleton_labels: [
                "normal",
                "clutching_chest",
                "headache",
                "staggering",
                "waving",
                "possible_collapse",
            ]
            .map(String::from)
            .to_vec(),
            skeleton_min_prob: 0.5,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Provider {
    Tensorrt,
    Cuda,
    Cpu,
}

/// ONNX Runtime and the pose model.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct Inference {
    pub library: String,
    pub providers: Vec<Provider>,
    pub require_gpu: bool,
    pub intra_threads: u32,
    pub intra_spinning: bool,
    pub pose_model: String,
    pub box_threshold: f64,
    pub nms_iou: f64,
}

impl Default for Inference {
    fn default() -> Self {
        Inference {
            library: String::new(),
            providers: vec![Provider::Tensorrt, Provider::Cuda, Provider::Cpu],
            require_gpu: false,
            intra_threads: 2,
            intra_spinning: false,
            pose_model: "models/yolo11n-pose.onnx".into(),
            box_threshold: 0.25,
            nms_iou: 0.7,
        }
    }
}

/// SPEC §4: the optional RGB path, a video classifier beside the pose path.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct Rgb {
    pub model: String,
    pub frames: u32,
    pub span_frames: u32,
    pub stride_frames: u32,
    pub size: u32,
    pub layout: RgbLayout,
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
    pub range: Vec<f64>,
    pub margin: f64,
    pub labels: Vec<String>,
    /// One label per line (`#` comments, blank lines skipped); when set,
    /// replaces `labels` (a Kinetics model has 400).
    pub labels_file: String,
    pub map: std::collections::BTreeMap<String, String>,
    pub min_prob: f64,
    pub confirmations: u32,
    pub intra_threads: u32,
    /// How much lower than the daemon's the RGB thread's priority is
    /// (nice, 0-19): how far it yields to the pose path when both want the
    /// CPU.
    pub nice: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum RgbLayout {
    #[default]
    Ncthw,
    Nthwc,
}

impl Default for Rgb {
    fn default() -> Self {
        Rgb {
            model: String::new(),
            frames: 16,
            span_frames: 48,
            stride_frames: 16,
            size: 224,
            layout: RgbLayout::Ncthw,
            mean: vec![0.45, 0.45, 0.45],
            std: vec![0.225, 0.225, 0.225],
            range: Vec::new(),
            margin: 0.1,
            labels: [
                "clutching_chest",
                "headache",
                "possible_collapse",
                "staggering",
                "waving",
                "normal",
            ]
            .map(String::from)
            .to_vec(),
            labels_file: String::new(),
            map: Default::default(),
            min_prob: 0.5,
            confirmations: 5,
            intra_threads: 1,
            nice: 10,
        }
    }
}

impl Rgb {
    /// What each of the model's outputs means, in logit order: a cue, or
    /// `None` for a label to ignore. A label named like a cue is that cue
    /// unless `map` says otherwise; any other label is ignored unless
    /// mapped.
    pub fn cues(&self) -> Vec<Option<crate::cue::Cue>> {
        self.labels
            .iter()
            .map(|l| {
                let meant = self.map.get(l).map_or(l.as_str(), String::as_str);
                if meant == "ignore" {
                    None
                } else {
                    meant.parse().ok()
                }
            })
            .collect()
    }
}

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

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum CameraBackend {
    /// A fixed camera: behaviours are logged, not performed.
    #[default]
    None,
    Tapo,
    Onvif,
}

/// Which Tapo login to use; `auto` detects (and remembers) it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum CameraLogin {
    #[default]
    Auto,
    Tpap,
    Secure,
    Legacy,
}

#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct Camera {
    pub backend: CameraBackend,
    pub host: Option<String>,
    /// 0 = the backend's own (Tapo 443, ONVIF 2020).
    pub port: u16,
    pub username: Option<String>,
    pub password: Option<SecretSource>,
    pub login: CameraLogin,
    pub onvif_profile: Option<String>,
    pub timeout_s: f64,
    pub home_preset: String,
    pub wall_preset: String,
    pub nod_deg: f64,
    pub double_take_deg: f64,
    pub lean_deg: f64,
    pub step_pause_s: f64,
    pub reassure_every_s: f64,
    pub retry_initial_s: f64,
    pub retry_max_s: f64,
    pub follow: bool,
    pub hfov_deg: f64,
    pub vfov_deg: f64,
    pub follow_dead_band: f64,
    pub follow_gain: f64,
    pub follow_max_step_deg: f64,
    pub follow_min_interval_s: f64,
    pub motor_speed_deg_s: f64,
    pub follow_settle_s: f64,
    pub follow_max_age_s: f64,
    pub stream_delay_s: f64,
    pub pan_limit_deg: f64,
    pub tilt_limit_deg: f64,
    pub sweep: bool,
    pub sweep_after_s: f64,
    pub sweep_range_deg: f64,
    pub sweep_step_deg: f64,
    pub sweep_step_s: f64,
    pub sweep_pause_s: f64,
    pub sweep_hours: String,
}

impl Default for Camera {
    fn default() -> Self {
        Camera {
            backend: CameraBackend::None,
            host: None,
            port: 0,
            username: None,
            password: None,
            login: CameraLogin::Auto,
            onvif_profile: None,
            timeout_s: 5.0,
            home_preset: "home".into(),
            wall_preset: "wall".into(),
            nod_deg: 5.0,
            double_take_deg: 10.0,
            lean_deg: 4.0,
            step_pause_s: 0.8,
            reassure_every_s: 12.0,
            retry_initial_s: 2.0,
            retry_max_s: 60.0,
            follow: true,
            hfov_deg: 100.0,
            vfov_deg: 56.0,
            follow_dead_band: 0.333,
            follow_gain: 0.7,
            follow_max_step_deg: 20.0,
            follow_min_interval_s: 1.0,
            motor_speed_deg_s: 30.0,
            follow_settle_s: 0.4,
            follow_max_age_s: 1.5,
            stream_delay_s: 0.8,
            pan_limit_deg: 170.0,
            tilt_limit_deg: 30.0,
            sweep: true,
            sweep_after_s: 60.0,
            sweep_range_deg: 60.0,
            sweep_step_deg: 10.0,
            sweep_step_s: 4.0,
            sweep_pause_s: 10.0,
            sweep_hours: "07:00-22:00".into(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct Api {
    pub listen: String,
    pub token: Option<SecretSource>,
}

impl Default for Api {
    fn default() -> Self {
        Api {
            listen: "127.0.0.1:8080".into(),
            token: None,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct Alerts {
    pub timeout_s: f64,
    pub retry_initial_s: f64,
    pub retry_max_s: f64,
    pub max_age_s: f64,
    pub webhook: Vec<Webhook>,
}

impl Default for Alerts {
    fn default() -> Self {
        Alerts {
            timeout_s: 10.0,
            retry_initial_s: 1.0,
            retry_max_s: 300.0,
            max_age_s: 86_400.0,
            webhook: Vec::new(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum WebhookKind {
    /// A JSON POST signed per the Standard Webhooks specification.
    #[default]
    Standard,
    /// An ntfy topic URL: a plain-text push notification, optional token.
    Ntfy,
}

#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Webhook {
    pub name: String,
    #[serde(default)]
    pub kind: WebhookKind,
    pub url: String,
    /// `whsec_...` signing secret (standard), or access token (ntfy).
    pub secret: Option<SecretSource>,
}

/// One thing wrong with the file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    pub line: Option<usize>,
    pub key: Option<String>,
    /// The value as written in the file, when there is one.
    pub value: Option<String>,
    pub message: String,
}

/// Everything wrong with one file, each line as `FILE:LINE: KEY = VALUE: PROBLEM`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct ConfigError {
    pub file: PathBuf,
    pub problems: Vec<Problem>,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, p) in self.problems.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{}", self.file.display())?;
            if let Some(line) = p.line {
                write!(f, ":{line}")?;
            }
            f.write_str(": ")?;
            match (&p.key, &p.value) {
                (Some(k), Some(v)) => write!(f, "{k} = {v}: ")?,
                (Some(k), None) => write!(f, "{k}: ")?,
                _ => {}
            }
            f.write_str(&p.message)?;
        }
        Ok(())
    }
}

/// Secrets resolved from their sources; held only by the running daemon.
#[derive(Debug, Clone, Default)]
pub struct Secrets {
    pub camera_password: Option<Secret>,
    pub source_password: Option<Secret>,
    pub api_token: Option<Secret>,
    /// In the order of `alerts.webhook`; `None` where none is configured.
    pub webhooks: Vec<Option<Secret>>,
}

/// Why an address beyond this machine needs a token.
pub const LISTEN_NEEDS_TOKEN: &str = "listening beyond this machine needs api.token (anyone who can answer can cancel an alarm); set a token or listen on 127.0.0.1";

impl Config {
    /// `run --listen ADDR`: the same rules as `api.listen`, reported
    /// against the command line (`file` is what names it in the message).
    pub fn override_listen(&mut self, file: &Path, addr: &str) -> Result<(), ConfigError> {
        let problem = match addr.parse::<SocketAddr>() {
            Err(e) => Some(format!("must be IP:PORT, like 127.0.0.1:8080 ({e})")),
            Ok(a) if !a.ip().is_loopback() && self.api.token.is_none() => {
                Some(LISTEN_NEEDS_TOKEN.to_owned())
            }
            Ok(_) => None,
        };
        match problem {
            Some(message) => Err(ConfigError {
                file: file.to_owned(),
                problems: vec![Problem {
                    line: None,
                    key: Some("--listen".into()),
                    value: Some(addr.to_owned()),
                    message,
                }],
            }),
            None => {
                self.api.listen = addr.to_owned();
                Ok(())
            }
        }
    }

    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
            file: path.to_owned(),
            problems: vec![Problem {
                line: None,
                key: None,
                value: None,
                message: format!("cannot read: {e}"),
            }],
        })?;
        Config::parse(path, &text)
    }

    /// Parses and validates `text`; `file` only names it in errors.
    pub fn parse(file: &Path, text: &str) -> Result<Config, ConfigError> {
        let index = SpanIndex::new(text);
        let fail = |problems| ConfigError {
            file: file.to_owned(),
            problems,
        };
        let mut config: Config =
            toml::from_str(text).map_err(|e| fail(vec![serde_problem(&e, &index, text)]))?;
        let mut problems = Vec::new();
        if !config.rgb.labels_file.is_empty() {
            match std::fs::read_to_string(&config.rgb.labels_file) {
                Ok(t) => {
                    config.rgb.labels = t
                        .lines()
                        .map(str::trim)
                        .filter(|l| !l.is_empty() && !l.starts_with('#'))
                        .map(String::from)
                        .collect();
                }
                Err(e) => {
                    let mut v = Validator {
                        index: &index,
                        text,
                        problems: Vec::new(),
                    };
                    let file = &config.rgb.labels_file;
                    v.problem("rgb.labels_file", &format!("cannot read {file}: {e}"));
                    problems = v.problems;
                }
            }
        }
        problems.extend(config.validate(&index, text));
        if problems.is_empty() {
            Ok(config)
        } else {
            Err(fail(problems))
        }
    }

    fn validate(&self, index: &SpanIndex, text: &str) -> Vec<Problem> {
        let mut v = Validator {
            index,
            text,
            problems: Vec::new(),
        };
        let p = &self.perception;
        v.range(
            "perception.keypoint_min_confidence",
            p.keypoint_min_confidence,
            0.0,
            1.0,
            "must be between 0 and 1",
        );
        v.int_range("perception.window_frames", p.window_frames, 8, 300);
        v.range(
            "perception.collapse_aspect_ratio",
            p.collapse_aspect_ratio,
            1.0 + f64::EPSILON,
            10.0,
            "must be > 1 (wider than tall) and at most 10",
        );
        v.seconds("perception.collapse_window_s", p.collapse_window_s, 60.0);
        if !(p.collapse_upright_ratio > 0.0 && p.collapse_upright_ratio < p.collapse_aspect_ratio) {
            v.problem(
                "perception.collapse_upright_ratio",
                "must be > 0 and below perception.collapse_aspect_ratio",
            );
        }
        v.range(
            "perception.collapse_hip_drop_share",
            p.collapse_hip_drop_share,
            0.2,
            2.0,
            "must be between 0.2 and 2 (shares of the standing height)",
        );
        if !(p.collapse_hip_drop_min_ratio > p.collapse_upright_ratio
            && p.collapse_hip_drop_min_ratio <= p.collapse_aspect_ratio)
        {
            v.problem(
                "perception.collapse_hip_drop_min_ratio",
                "must be above perception.collapse_upright_ratio and at most perception.collapse_aspect_ratio",
            );
        }
        v.seconds("perception.down_s", p.down_s, 600.0);
        v.range(
            "perception.down_stand_ratio",
            p.down_stand_ratio,
            0.2,
            1.0,
            "must be between 0.2 and 1 (box width over height)",
        );
        v.range(
            "perception.down_low_height",
            p.down_low_height,
            0.1,
            1.0,
            "must be between 0.1 and 1 (shares of the standing height)",
        );
        v.range(
            "perception.down_floor_margin",
            p.down_floor_margin,
            0.0,
            1.0,
            "must be between 0 and 1 (shares of the standing height)",
        );
        v.range(
            "perception.down_rest_drop",
            p.down_rest_drop,
            0.05,
            2.0,
            "must be between 0.05 and 2 (shares of the body's length)",
        );
        v.seconds("perception.palm_hold_s", p.palm_hold_s, 10.0);
        v.range(
            "perception.palm_head_clearance",
            p.palm_head_clearance,
            0.0,
            5.0,
            "must be between 0 and 5 shoulder widths",
        );
        v.seconds("perception.company_after_s", p.company_after_s, 60.0);
        v.int_range(
            "perception.confirm_skeleton_cues",
            p.confirm_skeleton_cues,
            1,
            100,
        );
        v.int_range(
            "perception.confirm_gestures_collapse",
            p.confirm_gestures_collapse,
            1,
            100,
        );

        let c = &self.controller;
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

        for (key, text) in [
            ("prompts.ask1", &self.prompts.ask1),
            ("prompts.ask2", &self.prompts.ask2),
            ("prompts.standdown", &self.prompts.standdown),
            ("prompts.stay", &self.prompts.stay),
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

        let cam = &self.camera;
        if cam.backend != CameraBackend::None {
            if cam.host.as_deref().is_none_or(|h| h.trim().is_empty()) {
                v.problem(
                    "camera.backend",
                    "needs camera.host (the camera's IP address or name)",
                );
            }
            if cam.password.is_none() {
                v.problem(
                    "camera.backend",
                    "needs camera.password (a file, env or credential source)",
                );
            }
            if cam.backend == CameraBackend::Onvif && cam.username.is_none() {
                v.problem(
                    "camera.backend",
                    "onvif needs camera.username (the camera account from the Tapo app)",
                );
            }
        }
        if cam.backend == CameraBackend::Tapo
            && cam.username.as_deref().is_some_and(|u| u != "admin")
        {
            v.problem(
                "camera.username",
                "must be \"admin\" for the Tapo local API (with the cloud account password)",
            );
        }
        v.range(
            "camera.timeout_s",
            cam.timeout_s,
            0.5,
            60.0,
            "must be between 0.5 and 60 seconds",
        );
        for (key, x) in [
            ("camera.nod_deg", cam.nod_deg),
            ("camera.double_take_deg", cam.double_take_deg),
            ("camera.lean_deg", cam.lean_deg),
        ] {
            v.range(key, x, 0.0, 45.0, "must be between 0 and 45 degrees");
        }
        v.range(
            "camera.step_pause_s",
            cam.step_pause_s,
            0.0,
            10.0,
            "must be between 0 and 10 seconds",
        );
        v.seconds("camera.reassure_every_s", cam.reassure_every_s, 3_600.0);
        v.seconds("camera.retry_initial_s", cam.retry_initial_s, 600.0);
        v.range(
            "camera.retry_max_s",
            cam.retry_max_s,
            cam.retry_initial_s,
            3_600.0,
            "must be at least camera.retry_initial_s and at most 3600 seconds",
        );
        for (key, x) in [
            ("camera.hfov_deg", cam.hfov_deg),
            ("camera.vfov_deg", cam.vfov_deg),
        ] {
            v.range(key, x, 10.0, 180.0, "must be between 10 and 180 degrees");
        }
        v.range(
            "camera.follow_dead_band",
            cam.follow_dead_band,
            0.0,
            0.9,
            "must be between 0 and 0.9 (a share of the frame; 0.333 is the middle third)",
        );
        v.range(
            "camera.follow_gain",
            cam.follow_gain,
            0.05,
            1.0,
            "must be between 0.05 and 1 (the share of the offset one move corrects)",
        );
        for (key, x) in [
            ("camera.follow_max_step_deg", cam.follow_max_step_deg),
            ("camera.sweep_step_deg", cam.sweep_step_deg),
        ] {
            v.range(key, x, 1.0, 90.0, "must be between 1 and 90 degrees");
        }
        v.range(
            "camera.follow_min_interval_s",
            cam.follow_min_interval_s,
            0.0,
            60.0,
            "must be between 0 and 60 seconds",
        );
        v.range(
            "camera.motor_speed_deg_s",
            cam.motor_speed_deg_s,
            1.0,
            360.0,
            "must be between 1 and 360 degrees per second",
        );
        v.range(
            "camera.follow_settle_s",
            cam.follow_settle_s,
            0.0,
            10.0,
            "must be between 0 and 10 seconds",
        );
        v.range(
            "camera.follow_max_age_s",
            cam.follow_max_age_s,
            0.1,
            10.0,
            "must be between 0.1 and 10 seconds",
        );
        v.range(
            "camera.stream_delay_s",
            cam.stream_delay_s,
            0.0,
            10.0,
            "must be between 0 and 10 seconds",
        );
        v.range(
            "camera.pan_limit_deg",
            cam.pan_limit_deg,
            0.0,
            180.0,
            "must be between 0 and 180 degrees",
        );
        v.range(
            "camera.tilt_limit_deg",
            cam.tilt_limit_deg,
            0.0,
            90.0,
            "must be between 0 and 90 degrees",
        );
        v.seconds("camera.sweep_after_s", cam.sweep_after_s, 86_400.0);
        v.range(
            "camera.sweep_range_deg",
            cam.sweep_range_deg,
            0.0,
            cam.pan_limit_deg.clamp(0.0, 180.0),
            "must be between 0 and camera.pan_limit_deg degrees",
        );
        v.range(
            "camera.sweep_step_s",
            cam.sweep_step_s,
            0.1,
            600.0,
            "must be between 0.1 and 600 seconds",
        );
        v.range(
            "camera.sweep_pause_s",
            cam.sweep_pause_s,
            0.0,
            3_600.0,
            "must be between 0 and 3600 seconds",
        );
        if let Err(e) = crate::camera::follow::Hours::parse(&cam.sweep_hours) {
            v.problem("camera.sweep_hours", &e);
        }
        for (key, name) in [
            ("camera.home_preset", &cam.home_preset),
            ("camera.wall_preset", &cam.wall_preset),
        ] {
            if cam.backend != CameraBackend::None && name.trim().is_empty() {
                v.problem(key, "must name a preset saved on the camera");
            }
        }

        match self.api.listen.parse::<SocketAddr>() {
            Err(e) => v.problem(
                "api.listen",
                &format!("must be IP:PORT, like 127.0.0.1:8080 ({e})"),
            ),
            // The answer cancels an escalation: nobody on the network may
            // send it anonymously (see ARCHITECTURE.md, threat model).
            Ok(addr) if !addr.ip().is_loopback() && self.api.token.is_none() => {
                v.problem("api.listen", LISTEN_NEEDS_TOKEN)
            }
            Ok(_) => {}
        }

        if self.display.speech && self.display.speech_command.is_empty() {
            v.problem(
                "display.speech_command",
                "must name a program when display.speech is on",
            );
        }

        let rgb = &self.rgb;
        v.int_range("rgb.frames", rgb.frames, 1, 64);
        v.int_range("rgb.span_frames", rgb.span_frames, rgb.frames.max(1), 300);
        // (Against a span that is itself out of range, the span's problem
        // is the one to report.)
        let span_ok = (rgb.frames.max(1)..=300).contains(&rgb.span_frames);
        v.int_range("rgb.stride_frames", rgb.stride_frames, 1, if span_ok { rgb.span_frames } else { 300 });
        v.int_range("rgb.size", rgb.size, 32, 512);
        v.int_range("rgb.confirmations", rgb.confirmations, 1, 30);
        v.int_range("rgb.intra_threads", rgb.intra_threads, 1, 64);
        v.int_range("rgb.nice", rgb.nice, 0, 19);
        v.range("rgb.margin", rgb.margin, 0.0, 1.0, "must be between 0 and 1 (a share of the box)");
        v.range("rgb.min_prob", rgb.min_prob, 0.0, 1.0, "must be between 0 and 1");
        if rgb.range.is_empty() {
            if rgb.mean.len() != 3 || rgb.mean.iter().any(|m| !m.is_finite()) {
                v.problem("rgb.mean", "must be three numbers, one per channel (R, G, B)");
            }
            if rgb.std.len() != 3 || rgb.std.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
                v.problem("rgb.std", "must be three numbers above 0, one per channel (R, G, B)");
            }
        } else if !(rgb.range.len() == 2
            && rgb.range.iter().all(|x| x.is_finite())
            && rgb.range[0] < rgb.range[1])
        {
            v.problem("rgb.range", "must be [lo, hi] with lo < hi, or empty to use mean and std");
        }
        if rgb.labels.is_empty() {
            v.problem("rgb.labels", "must name the model's outputs in logit order");
        }
        let mut seen = std::collections::HashSet::new();
        if let Some(dup) = rgb.labels.iter().find(|l| !seen.insert(l.as_str())) {
            v.problem("rgb.labels", &format!("names {dup:?} twice"));
        }
        for (label, meant) in &rgb.map {
            if !rgb.labels.contains(label) {
                v.problem("rgb.map", &format!("maps {label:?}, which is not in rgb.labels"));
            }
            if meant != "ignore" && meant.parse::<crate::cue::Cue>().is_err() {
                v.problem(
                    "rgb.map",
                    &format!("maps {label:?} to {meant:?}: expected a cue (clutching_chest, headache, possible_collapse, staggering, waving, palm, normal) or \"ignore\""),
                );
            }
        }
        let inf = &self.inference;
        if inf.providers.is_empty() {
            v.problem(
                "inference.providers",
                "must name at least one of \"tensorrt\", \"cuda\", \"cpu\"",
            );
        }
        v.int_range("inference.intra_threads", inf.intra_threads, 1, 64);
        v.range(
            "inference.box_threshold",
            inf.box_threshold,
            0.0,
            1.0,
            "must be between 0 and 1",
        );
        v.range(
            "inference.nms_iou",
            inf.nms_iou,
            0.0,
            1.0,
            "must be between 0 and 1",
        );
        if inf.pose_model.trim().is_empty() {
            v.problem("inference.pose_model", "must name the pose model file");
        }

        let src = &self.source;
        v.seconds("source.io_timeout_s", src.io_timeout_s, 300.0);
        v.seconds("source.watchdog_s", src.watchdog_s, 300.0);
        v.seconds("source.reconnect_initial_s", src.reconnect_initial_s, 300.0);
        v.seconds("source.reconnect_max_s", src.reconnect_max_s, 3_600.0);
        if src.reconnect_max_s < src.reconnect_initial_s {
            v.problem(
                "source.reconnect_max_s",
                "must be >= source.reconnect_initial_s",
            );
        }
        v.seconds("source.healthy_after_s", src.healthy_after_s, 86_400.0);
        for (key, x) in [
            ("source.max_width", src.max_width),
            ("source.max_height", src.max_height),
        ] {
            if x != 0 && !(16..=8192).contains(&x) {
                v.problem(
                    key,
                    "must be 0 (the stream's own size) or between 16 and 8192",
                );
            }
        }
        v.int_range("source.decode_threads", src.decode_threads, 0, 16);
        if src.password.is_some() && src.url.is_empty() {
            v.problem("source.password", "is set but source.url is empty");
        }
        if src.url.contains("://") && !src.url.starts_with("file:") {
            match reqwest::Url::parse(&src.url) {
                Err(e) => v.problem("source.url", &format!("is not a URL: {e}")),
                Ok(u) if u.password().is_some() => v.problem(
                    "source.url",
                    "must not contain the password; use source.password = { file = ... } or { env = ... }",
                ),
                Ok(u) if src.password.is_some() && u.username().is_empty() => {
                    v.problem("source.url", "names no user for source.password (rtsp://USER@host/stream2)")
                }
                Ok(_) => {}
            }
        }

        let a = &self.alerts;
        v.seconds("alerts.timeout_s", a.timeout_s, 300.0);
        v.seconds("alerts.retry_initial_s", a.retry_initial_s, 3_600.0);
        v.seconds("alerts.retry_max_s", a.retry_max_s, 86_400.0);
        if a.retry_max_s < a.retry_initial_s {
            v.problem("alerts.retry_max_s", "must be >= alerts.retry_initial_s");
        }
        v.seconds("alerts.max_age_s", a.max_age_s, 30.0 * 86_400.0);
        for (key, text) in [
            ("daemon.device_name", &self.daemon.device_name),
            ("daemon.room", &self.daemon.room),
        ] {
            if text.trim().is_empty() {
                v.problem(
                    key,
                    "must not be empty (it tells caregivers which device is calling)",
                );
            }
        }
        for (i, w) in self.alerts.webhook.iter().enumerate() {
            if w.kind == WebhookKind::Standard && w.secret.is_none() {
                v.problem(
                    &format!("alerts.webhook[{i}].name"),
                    "needs a secret (the whsec_... signing secret the receiver verifies)",
                );
            }
            if w.name.trim().is_empty() {
                v.problem(&format!("alerts.webhook[{i}].name"), "must not be empty");
            }
            if !(w.url.starts_with("http://") || w.url.starts_with("https://")) {
                v.problem(
                    &format!("alerts.webhook[{i}].url"),
                    "must start with http:// or https://",
                );
            }
            if self.alerts.webhook[..i].iter().any(|o| o.name == w.name) {
                v.problem(
                    &format!("alerts.webhook[{i}].name"),
                    "is used by another webhook",
                );
            }
        }
        v.problems
    }

    pub fn controller_config(&self) -> ControllerConfig {
        let c = &self.controller;
        let d = Duration::from_secs_f64;
        ControllerConfig {
            timings: Timings {
                ask: d(c.ask_s),
                wait: d(c.wait_s),
                standdown: d(c.standdown_s),
                alert_cooldown: d(c.alert_cooldown_s),
                attend_absent: d(c.attend_absent_s),
                stay_timeout: d(c.stay_timeout_s),
                privacy: d(c.privacy_timeout_s),
            },
            prompts: self.prompts.clone(),
        }
    }

    /// Reads every configured secret. Errors name the key and the source,
    /// never the secret.
    pub fn resolve_secrets(
        &self,
        file: &Path,
        credentials_dir: Option<&Path>,
    ) -> Result<Secrets, ConfigError> {
        let index = std::fs::read_to_string(file)
            .map(|t| SpanIndex::new(&t))
            .unwrap_or_default();
        let mut problems = Vec::new();
        let mut get =
            |key: String, src: &SecretSource, check: fn(&str) -> Result<(), String>| match src
                .resolve(credentials_dir)
                .map_err(|e| e.to_string())
                .and_then(|s| {
                    check(s.expose())?;
                    Ok(s)
                }) {
                Ok(s) => Some(s),
                Err(message) => {
                    problems.push(Problem {
                        line: index.line_of_key(&key),
                        key: Some(key),
                        value: None,
                        message,
                    });
                    None
                }
            };
        let any = |_: &str| Ok(());
        let signing_key = |s: &str| {
            crate::alert::sign::WebhookKey::parse(s)
                .map(|_| ())
                .map_err(|e| e.to_string())
        };
        let camera_password = self
            .camera
            .password
            .as_ref()
            .and_then(|s| get("camera.password".into(), s, any));
        let api_token = self
            .api
            .token
            .as_ref()
            .and_then(|s| get("api.token".into(), s, any));
        let source_password = self
            .source
            .password
            .as_ref()
            .and_then(|s| get("source.password".into(), s, any));
        let webhooks = self
            .alerts
            .webhook
            .iter()
            .enumerate()
            .map(|(i, w)| {
                let check: fn(&str) -> Result<(), String> = match w.kind {
                    WebhookKind::Standard => signing_key,
                    WebhookKind::Ntfy => any,
                };
                w.secret
                    .as_ref()
                    .and_then(|s| get(format!("alerts.webhook[{i}].secret"), s, check))
            })
            .collect();
        if problems.is_empty() {
            Ok(Secrets {
                camera_password,
                source_password,
                api_token,
                webhooks,
            })
        } else {
            Err(ConfigError {
                file: file.to_owned(),
                problems,
            })
        }
    }
}

struct Validator<'a> {
    index: &'a SpanIndex,
    text: &'a str,
    problems: Vec<Problem>,
}

impl Validator<'_> {
    fn problem(&mut self, key: &str, message: &str) {
        self.problems.push(Problem {
            line: self.index.line_of_key(key),
            key: Some(key.to_owned()),
            value: self.index.value_text(key, self.text).map(str::to_owned),
            message: message.to_owned(),
        });
    }

    fn range(&mut self, key: &str, x: f64, lo: f64, hi: f64, message: &str) {
        if !(x.is_finite() && x >= lo && x <= hi) {
            self.problem(key, message);
        }
    }

    fn seconds(&mut self, key: &str, x: f64, max: f64) {
        if !(x.is_finite() && x > 0.0) {
            self.problem(key, "must be > 0");
        } else if x < 0.001 {
            self.problem(
                key,
                "must be at least 0.001 (the controller counts in milliseconds)",
            );
        } else if x > max {
            self.problem(key, &format!("must be at most {max} seconds"));
        }
    }

    fn int_range(&mut self, key: &str, x: u32, lo: u32, hi: u32) {
        if x < lo || x > hi {
            self.problem(key, &format!("must be between {lo} and {hi}"));
        }
    }
}

/// Turns serde's error (syntax, type, unknown key) into a located problem.
fn serde_problem(e: &toml::de::Error, index: &SpanIndex, text: &str) -> Problem {
    let span = e.span();
    let key = span
        .as_ref()
        .and_then(|s| index.path_at(s.start))
        .map(str::to_owned);
    let mut message = e.message().trim().replace('\n', " ");
    if message.starts_with("unknown field") {
        message = message.replacen("unknown field", "unknown key", 1);
    }
    Problem {
        line: span.as_ref().map(|s| index.line_of(s.start)),
        value: key
            .as_deref()
            .and_then(|k| index.value_text(k, text))
            .filter(|v| !v.starts_with('{') && v.len() <= 60)
            .map(str::to_owned),
        key,
        message,
    }
}

#[cfg(test)]
mod tests;
