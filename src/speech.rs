//! The prompts spoken aloud (`display.speech`): a child process that nobody
//! waits for, so a slow or missing speech engine never holds anything up.

use tracing::warn;

/// Says `text` with `cmd` (a program and its arguments; the text last).
/// `tap`: the voice path, told while the loudspeaker talks (what the
/// microphone hears then is nuni's own voice).
pub fn say(cmd: &[String], text: &str, tap: Option<std::sync::Arc<crate::voice::tap::Tap>>) {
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
            if let Some(t) = &tap {
                t.talking();
            }
            tokio::spawn(async move {
                let _ = child.wait().await;
                if let Some(t) = tap {
                    t.quiet(std::time::Instant::now());
                }
            });
        }
        Err(e) => warn!(program = %prog, error = %e, "cannot speak the prompt"),
    }
}
