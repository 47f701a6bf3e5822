//! The prompts spoken aloud (`display.speech`): a child process that nobody
//! waits for, so a slow or missing speech engine never holds anything up.

use std::time::Duration;
use tracing::warn;

/// Longer than any prompt takes to say (the longest, the confirmation
/// question, is about 4 s in espeak-ng).
const LONGEST_PROMPT: Duration = Duration::from_secs(30);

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
            let prog = prog.clone();
            tokio::spawn(async move {
                // A speech engine that never ends would leave nuni forever
                // "talking", and every answer heard as its own echo.
                if tokio::time::timeout(LONGEST_PROMPT, child.wait())
                    .await
                    .is_err()
                {
                    warn!(program = %prog, "the prompt's speech took over {LONGEST_PROMPT:?}: stopped");
                    let _ = child.kill().await;
                }
                if let Some(t) = tap {
                    t.quiet(std::time::Instant::now());
                }
            });
        }
        Err(e) => warn!(program = %prog, error = %e, "cannot speak the prompt"),
    }
}
