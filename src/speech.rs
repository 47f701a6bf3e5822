//! The prompts spoken aloud (`display.speech`): a child process that nobody
//! waits for, so a slow or missing speech engine never holds anything up.

use tracing::warn;

/// Says `text` with `cmd` (a program and its arguments; the text last).
pub fn say(cmd: &[String], text: &str) {
    let Some((prog, args)) = cmd.split_first() else {
        return;
    };
    match tokio::process::Command::new(prog)
        .args(args)
        .arg(text)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .kill_on_drop(false)
        .spawn()
    {
        Ok(mut child) => {
            tokio::spawn(async move {
                let _ = child.wait().await;
            });
        }
        Err(e) => warn!(program = %prog, error = %e, "cannot speak the prompt"),
    }
}
