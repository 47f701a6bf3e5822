//! Everything the daemon needs on this device, found or installed: ONNX
//! Runtime's library (loaded, as the daemon loads it), the pose model
//! (loaded, its shape checked), and the voice path's models. What is
//! missing is installed by the script the package ships
//! (`nuni-prepare-models`), run as a child whose output the page shows as
//! it goes, with the time it has taken and what to expect (an export of
//! the pose model takes minutes, and a first one downloads PyTorch).

use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// What one thing the daemon needs is.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Need {
    /// "runtime", "pose", "vad" or "whisper".
    pub id: &'static str,
    pub what: &'static str,
    pub path: String,
    pub ok: bool,
    pub words: String,
    /// Whether setup can install it (`nuni-prepare-models`).
    pub installable: bool,
    /// How long installing it takes, in words.
    pub takes: &'static str,
}

/// Each thing the daemon (and setup's own checks) need, as `cfg` names it.
pub fn check(cfg: &crate::config::Config) -> Vec<Need> {
    let runtime = crate::onnx::Runtime::from_config(&cfg.inference, &std::env::temp_dir());
    let mut needs = vec![Need {
        id: "runtime",
        what: "ONNX Runtime",
        path: cfg.inference.library.clone(),
        ok: runtime.is_ok(),
        words: match &runtime {
            Ok(_) => "loads".into(),
            Err(e) => e.to_string(),
        },
        // JetPack's build (CUDA, TensorRT) is copied by hand: docs/operations.md.
        installable: false,
        takes: "",
    }];
    let pose = &cfg.inference.pose_model;
    let (ok, words) = match (&runtime, Path::new(pose).is_file()) {
        (_, false) => (false, "missing".to_owned()),
        (Ok(rt), true) => match crate::perception::build::pose_model(cfg, rt) {
            Ok(_) => (true, "loads, the shape nuni expects".to_owned()),
            Err(e) => (false, e.to_string()),
        },
        (Err(_), true) => (false, "present; not loaded without ONNX Runtime".to_owned()),
    };
    needs.push(Need {
        id: "pose",
        what: "the pose model (YOLO11n-pose)",
        path: pose.clone(),
        ok,
        words,
        installable: true,
        takes: "seconds from a cache; an export takes 10 to 20 minutes the first time (it installs PyTorch, about 6 GB)",
    });
    let v = &cfg.voice;
    let file = |id, what, path: &str, dir: bool, takes| {
        let p = Path::new(path);
        let ok = if dir { p.is_dir() } else { p.is_file() };
        Need {
            id,
            what,
            path: path.to_owned(),
            ok,
            words: if ok { "present" } else { "missing" }.into(),
            installable: true,
            takes,
        }
    };
    needs.push(file(
        "vad",
        "the voice activity model (Silero VAD)",
        &v.model,
        false,
        "seconds (a 2 MB download)",
    ));
    if v.recogniser == crate::config::Recogniser::Whisper {
        needs.push(file(
            "whisper",
            "the speech recogniser (Whisper tiny.en)",
            &v.whisper_model,
            true,
            "about a minute (a 400 MB download, converted and checked)",
        ));
    }
    needs
}

/// Where `cfg` puts the installable thing `id`.
pub fn path_of(cfg: &crate::config::Config, id: &str) -> Option<String> {
    match id {
        "pose" => Some(cfg.inference.pose_model.clone()),
        "vad" => Some(cfg.voice.model.clone()),
        "whisper" => Some(cfg.voice.whisper_model.clone()),
        _ => None,
    }
}

/// The arguments of `nuni-prepare-models` that install `id`.
pub fn prepare_args(id: &str) -> Option<&'static [&'static str]> {
    match id {
        "pose" => Some(&[]),
        "vad" => Some(&["--vad"]),
        "whisper" => Some(&["--whisper"]),
        _ => None,
    }
}

/// An install as it goes.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Progress {
    pub id: String,
    pub running: bool,
    pub elapsed_s: f64,
    /// The newest lines it wrote.
    pub lines: Vec<String>,
    /// How it ended, in words.
    pub outcome: Option<String>,
    pub ok: bool,
}

/// Lines of the script's output kept for the page.
const LINES: usize = 12;

/// A running install: its progress, and the task that owns the child.
#[derive(Debug)]
pub struct Install {
    started: Instant,
    progress: Arc<Mutex<Progress>>,
    pub task: tokio::task::JoinHandle<()>,
}

impl Install {
    /// Runs `command` (the script and its first arguments) with `args`,
    /// installing to `dest` (`NUNI_MODEL_DEST`).
    pub fn start(
        id: &str,
        command: &[String],
        args: &[&str],
        dest: &str,
    ) -> Result<Install, String> {
        use tokio::io::AsyncBufReadExt as _;
        let (prog, first) = command.split_first().ok_or("no prepare command")?;
        let mut child = tokio::process::Command::new(prog)
            .args(first)
            .args(args)
            .env("NUNI_MODEL_DEST", dest)
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .kill_on_drop(true)
            .spawn()
            .map_err(|e| format!("cannot run {prog}: {e}"))?;
        let progress = Arc::new(Mutex::new(Progress {
            id: id.to_owned(),
            running: true,
            elapsed_s: 0.0,
            lines: Vec::new(),
            outcome: None,
            ok: false,
        }));
        let (out, err) = (child.stdout.take(), child.stderr.take());
        let p = progress.clone();
        let started = Instant::now();
        let task = tokio::spawn(async move {
            let keep = |p: &Mutex<Progress>, line: String| {
                let mut g = p.lock().unwrap_or_else(|e| e.into_inner());
                g.lines.push(line);
                let extra = g.lines.len().saturating_sub(LINES);
                g.lines.drain(..extra);
            };
            let read_out = async {
                if let Some(o) = out {
                    let mut l = tokio::io::BufReader::new(o).lines();
                    while let Ok(Some(line)) = l.next_line().await {
                        keep(&p, line);
                    }
                }
            };
            let read_err = async {
                if let Some(e) = err {
                    let mut l = tokio::io::BufReader::new(e).lines();
                    while let Ok(Some(line)) = l.next_line().await {
                        keep(&p, line);
                    }
                }
            };
            tokio::join!(read_out, read_err);
            let status = child.wait().await;
            let mut g = p.lock().unwrap_or_else(|e| e.into_inner());
            g.running = false;
            g.elapsed_s = started.elapsed().as_secs_f64();
            (g.ok, g.outcome) = match status {
                Ok(s) if s.success() => (true, Some("installed".into())),
                Ok(s) => (false, Some(format!("failed ({s}): see its last lines"))),
                Err(e) => (false, Some(format!("could not be waited for: {e}"))),
            };
        });
        Ok(Install {
            started,
            progress,
            task,
        })
    }

    pub fn progress(&self) -> Progress {
        let mut p = self
            .progress
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone();
        if p.running {
            p.elapsed_s = self.started.elapsed().as_secs_f64();
            // Its task is its owner: one that ended without saying how died.
            if self.task.is_finished() {
                p.running = false;
                p.outcome = Some("stopped before it was done; try again".into());
            }
        }
        p
    }
}
