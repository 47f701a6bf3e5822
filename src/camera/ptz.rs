//! One face for the two camera backends: moves in degrees, presets by
//! name, and privacy where the backend has it. Also the construction from
//! config, shared by the daemon and `nuni camera …`.

use std::sync::Arc;
use std::time::Duration;

use super::onvif::{Onvif, OnvifConfig, OnvifError};
use super::tapo::{LoginKind, Tapo, TapoConfig, TapoError};
use crate::config::{Camera as CameraConfig, CameraBackend, CameraLogin};

/// ONVIF's pan/tilt space is normalized to -1..1. Tapo C2xx cover about
/// ±180° pan and ±57° tilt (114° range) [inferred from the spec sheets;
/// check with `nuni camera move` on the installed camera].
const ONVIF_PAN_DEG: f64 = 180.0;
const ONVIF_TILT_DEG: f64 = 57.0;

#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    #[error(transparent)]
    Tapo(#[from] TapoError),
    #[error(transparent)]
    Onvif(#[from] OnvifError),
    #[error(
        "no preset named {0:?} on the camera: aim it and run `nuni camera presets save {0}` (or set the preset name in [camera])"
    )]
    NoPreset(String),
    #[error("{0} is not available over ONVIF")]
    Unsupported(&'static str),
    #[error("camera.{0} is missing")]
    Config(&'static str),
}

#[derive(Debug, Clone)]
pub enum Ptz {
    Tapo(Arc<Tapo>),
    Onvif(Arc<Onvif>),
}

impl Ptz {
    /// From `[camera]`; `None` for backend "none".
    pub fn from_config(
        cfg: &CameraConfig,
        password: Option<&str>,
    ) -> Result<Option<Ptz>, CameraError> {
        let host = || {
            cfg.host
                .clone()
                .filter(|h| !h.trim().is_empty())
                .ok_or(CameraError::Config("host"))
        };
        let password = || {
            password
                .map(str::to_string)
                .ok_or(CameraError::Config("password"))
        };
        let timeout = Duration::from_secs_f64(cfg.timeout_s);
        Ok(match cfg.backend {
            CameraBackend::None => None,
            CameraBackend::Tapo => Some(Ptz::Tapo(Arc::new(Tapo::new(TapoConfig {
                host: host()?,
                port: if cfg.port == 0 { 443 } else { cfg.port },
                username: cfg.username.clone().unwrap_or_else(|| "admin".into()),
                password: password()?,
                login: match cfg.login {
                    CameraLogin::Auto => None,
                    CameraLogin::Tpap => Some(LoginKind::Tpap),
                    CameraLogin::Secure => Some(LoginKind::Secure),
                    CameraLogin::Legacy => Some(LoginKind::Legacy),
                },
                timeout,
            })?))),
            CameraBackend::Onvif => Some(Ptz::Onvif(Arc::new(Onvif::new(OnvifConfig {
                host: host()?,
                port: if cfg.port == 0 { 2020 } else { cfg.port },
                username: cfg
                    .username
                    .clone()
                    .ok_or(CameraError::Config("username"))?,
                password: password()?,
                profile: cfg.onvif_profile.clone(),
                timeout,
            })?))),
        })
    }

    pub fn has_privacy(&self) -> bool {
        matches!(self, Ptz::Tapo(_))
    }

    /// Relative move: +pan right, +tilt up, degrees.
    pub async fn nudge(&self, pan: f64, tilt: f64) -> Result<(), CameraError> {
        match self {
            Ptz::Tapo(t) => {
                let (x, y) = (pan.round() as i32, tilt.round() as i32);
                if (x, y) == (0, 0) {
                    // (0,0) is refused by some firmware (-60102).
                    return Ok(());
                }
                Ok(t.move_by(x, y).await?)
            }
            Ptz::Onvif(o) => Ok(o
                .relative_move(pan / ONVIF_PAN_DEG, tilt / ONVIF_TILT_DEG)
                .await?),
        }
    }

    /// (id, name) of every preset.
    pub async fn presets(&self) -> Result<Vec<(String, String)>, CameraError> {
        Ok(match self {
            Ptz::Tapo(t) => t
                .presets()
                .await?
                .into_iter()
                .map(|p| (p.id, p.name))
                .collect(),
            Ptz::Onvif(o) => o
                .presets()
                .await?
                .into_iter()
                .map(|p| (p.token, p.name))
                .collect(),
        })
    }

    pub async fn goto_preset_id(&self, id: &str) -> Result<(), CameraError> {
        match self {
            Ptz::Tapo(t) => Ok(t.goto_preset(id).await?),
            Ptz::Onvif(o) => Ok(o.goto_preset(id).await?),
        }
    }

    pub async fn privacy(&self) -> Result<bool, CameraError> {
        match self {
            Ptz::Tapo(t) => Ok(t.lens_mask().await?),
            Ptz::Onvif(_) => Err(CameraError::Unsupported("privacy mode")),
        }
    }

    pub async fn set_privacy(&self, on: bool) -> Result<(), CameraError> {
        match self {
            Ptz::Tapo(t) => Ok(t.set_lens_mask(on).await?),
            Ptz::Onvif(_) => Err(CameraError::Unsupported("privacy mode")),
        }
    }
}
