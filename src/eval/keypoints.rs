//! Where an evaluated clip's poses come from: a keypoints JSONL as it is,
//! or a video through the pose model, cached by the video's and the model's
//! content (and the detection thresholds), so a re-run that only changes the
//! rules takes seconds.

use crate::config::Config;
use crate::onnx::{Runtime, RuntimeError};
use crate::perception::build;
use crate::perception::extract::{self, ExtractError};
use crate::perception::pose::{self, PoseFrame};
use crate::perception::yolo::YoloPose;
use sha2::{Digest, Sha256};
use std::io::Write as _;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum KeypointsError {
    #[error("{path}: {message}", path = .path.display())]
    File { path: PathBuf, message: String },
    #[error(transparent)]
    Jsonl(#[from] pose::JsonlError),
    #[error(transparent)]
    Model(#[from] RuntimeError),
    #[error("{path}: {source}", path = .path.display())]
    Extract {
        path: PathBuf,
        #[source]
        source: ExtractError,
    },
}

/// How a clip's poses were had.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Origin {
    Keypoints,
    Cached,
    Extracted,
}

impl Origin {
    /// How progress lines name it.
    pub fn as_str(self) -> &'static str {
        match self {
            Origin::Keypoints => "keypoints",
            Origin::Cached => "cached",
            Origin::Extracted => "extracted",
        }
    }
}

/// Bump when what is cached changes meaning.
const CACHE_FORMAT: &str = "nuni-eval-keypoints-4";

/// `$XDG_CACHE_HOME/nuni/eval` (or `~/.cache/nuni/eval`).
pub fn default_cache() -> PathBuf {
    std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
        .unwrap_or_else(std::env::temp_dir)
        .join("nuni/eval")
}

#[derive(Debug)]
pub struct Poses<'a> {
    cfg: &'a Config,
    cache: Option<PathBuf>,
    /// The pose model file's hash, read at the first video.
    model_hash: Option<String>,
    /// Loaded at the first video not in the cache, so a run that only
    /// changes the rules never starts ONNX Runtime.
    model: Option<YoloPose>,
    /// Each video's key, once hashed.
    keys: std::collections::HashMap<PathBuf, String>,
    /// Frames as the camera would have sent them (`--as-camera`).
    camera: Option<extract::AsCamera>,
}

pub(super) fn file_error(path: &Path, e: impl std::fmt::Display) -> KeypointsError {
    KeypointsError::File {
        path: path.to_owned(),
        message: e.to_string(),
    }
}

pub(super) fn sha256_of(path: &Path) -> Result<String, KeypointsError> {
    use std::io::Read as _;
    let mut f = std::fs::File::open(path).map_err(|e| file_error(path, e))?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = f.read(&mut buf).map_err(|e| file_error(path, e))?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(hex(&h.finalize()))
}

pub(super) fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

impl<'a> Poses<'a> {
    /// `cache`: where extracted keypoints are kept (`None`: not kept).
    pub fn new(cfg: &'a Config, cache: Option<PathBuf>) -> Poses<'a> {
        Poses {
            cfg,
            cache,
            model_hash: None,
            model: None,
            keys: Default::default(),
            camera: None,
        }
    }

    /// Every video as the camera's substream would have sent it: its frame
    /// rate at most the camera's, each frame scaled down to fit its size
    /// (aspect kept) before the model.
    pub fn seen_by(mut self, camera: Option<extract::AsCamera>) -> Self {
        self.camera = camera;
        self.keys.clear();
        self
    }

    fn model_hash(&mut self) -> Result<String, KeypointsError> {
        if self.model_hash.is_none() {
            self.model_hash = Some(sha256_of(Path::new(&self.cfg.inference.pose_model))?);
        }
        Ok(self.model_hash.clone().expect("just read"))
    }

    fn model(&mut self) -> Result<&mut YoloPose, KeypointsError> {
        if self.model.is_none() {
            let rt = Runtime::from_config(&self.cfg.inference, &self.cfg.daemon.state_dir())?;
            self.model = Some(build::pose_model(self.cfg, &rt)?);
        }
        Ok(self.model.as_mut().expect("just loaded"))
    }

    /// What a video's poses are cached under: its content, the model's,
    /// and the detection thresholds (hashed once per video). The poses
    /// follow from it, so whatever is derived from them (the RGB path's
    /// clips) can be cached under it too.
    pub fn key(&mut self, path: &Path) -> Result<String, KeypointsError> {
        if let Some(k) = self.keys.get(path) {
            return Ok(k.clone());
        }
        let video_hash = sha256_of(path)?;
        let inf = &self.cfg.inference;
        let (box_threshold, nms_iou) = (inf.box_threshold, inf.nms_iou);
        let model_hash = self.model_hash()?;
        // The video's own size keeps the key it always had.
        let fit = self
            .camera
            .map(|c| format!("camera {}x{}@{}", c.size.0, c.size.1, c.fps));
        let key = {
            let mut h = Sha256::new();
            for part in [
                CACHE_FORMAT,
                &video_hash,
                &model_hash,
                &box_threshold.to_string(),
                &nms_iou.to_string(),
            ]
            .into_iter()
            .chain(fit.as_deref())
            {
                h.update(part.as_bytes());
                h.update([0]);
            }
            hex(&h.finalize())
        };
        self.keys.insert(path.to_owned(), key.clone());
        Ok(key)
    }

    /// The clip's poses, and how they were had.
    pub fn of(&mut self, path: &Path) -> Result<(Vec<PoseFrame>, Origin), KeypointsError> {
        let name = path.display().to_string();
        if path.extension().is_some_and(|e| e == "jsonl") {
            let text = std::fs::read_to_string(path).map_err(|e| file_error(path, e))?;
            return Ok((pose::parse_jsonl(&name, &text)?, Origin::Keypoints));
        }
        let key = self.key(path)?;
        let cached = self.cache.as_ref().map(|d| d.join(format!("{key}.jsonl")));
        if let Some(c) = cached.as_ref().filter(|c| c.is_file()) {
            let text = std::fs::read_to_string(c).map_err(|e| file_error(c, e))?;
            // A damaged cache entry is re-made, not trusted.
            if let Ok(frames) = pose::parse_jsonl(&c.display().to_string(), &text) {
                return Ok((frames, Origin::Cached));
            }
        }
        let mut frames = Vec::new();
        let camera = self.camera;
        extract::extract(self.model()?, &name, camera, |f| {
            frames.push(f);
            Ok(())
        })
        .map_err(|source| KeypointsError::Extract {
            path: path.to_owned(),
            source,
        })?;
        if let Some(c) = cached {
            store(&c, &frames)?;
        }
        Ok((frames, Origin::Extracted))
    }
}

/// Writes a cache entry whole or not at all.
fn store(path: &Path, frames: &[PoseFrame]) -> Result<(), KeypointsError> {
    let dir = path.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| file_error(dir, e))?;
    let tmp = path.with_extension("jsonl.tmp");
    let mut w =
        std::io::BufWriter::new(std::fs::File::create(&tmp).map_err(|e| file_error(&tmp, e))?);
    for f in frames {
        let line = serde_json::to_string(f).map_err(|e| file_error(&tmp, e))?;
        writeln!(w, "{line}").map_err(|e| file_error(&tmp, e))?;
    }
    w.flush().map_err(|e| file_error(&tmp, e))?;
    drop(w);
    std::fs::rename(&tmp, path).map_err(|e| file_error(path, e))
}
