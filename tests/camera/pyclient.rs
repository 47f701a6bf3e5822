//! Running a third-party Python client script from tests/support (in the
//! venv scripts/setup makes) and reading its one-JSON-object-per-line
//! output: `{"step", "ok", "result", "error"}`.

use serde_json::Value;

use crate::common;

pub struct Step {
    pub name: String,
    pub ok: bool,
    pub result: Value,
    pub error: String,
}

/// Runs `tests/support/<script>` with `args`; panics if it printed nothing.
pub async fn run(script: &str, args: &[String]) -> Vec<Step> {
    let path = format!("{}/tests/support/{script}", env!("CARGO_MANIFEST_DIR"));
    let out = tokio::process::Command::new(common::python())
        .arg(&path)
        .args(args)
        // zeep and friends may write caches under $HOME.
        .env("HOME", std::env::temp_dir())
        .kill_on_drop(true)
        .output()
        .await
        .unwrap_or_else(|e| panic!("run {script}: {e}"));
    let steps: Vec<Step> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| {
            let v: Value = serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}"));
            Step {
                name: v["step"].as_str().unwrap_or("").to_string(),
                ok: v["ok"].as_bool().unwrap_or(false),
                result: v["result"].clone(),
                error: v["error"].as_str().unwrap_or("").to_string(),
            }
        })
        .collect();
    assert!(
        !steps.is_empty(),
        "{script} printed nothing; stderr:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    steps
}

/// The step called `name`.
pub fn step<'a>(steps: &'a [Step], name: &str) -> &'a Step {
    steps
        .iter()
        .find(|s| s.name == name)
        .unwrap_or_else(|| panic!("no step {name}"))
}
