//! What was said: a recogniser behind one small interface, given one
//! utterance as a WAV file and returning the words it heard.
//!
//! Built in: PocketSphinx (Debian's `pocketsphinx` with
//! `pocketsphinx-en-us`), with a grammar of the configured answers beside
//! a loop of common words, so that speech which is no answer has somewhere
//! else to go. It is weak on 8 kHz telephone-band audio (docs/voice.md: measured);
//! the controller's policy is what keeps that safe. `command` runs any
//! program the installer provides (a keyword spotter with its model and
//! tokens: docs/voice.md, "The recognisers") the same way. Each run is a child
//! process with a time limit: a recogniser that hangs or crashes costs one
//! utterance its words, never the daemon.

use super::Phrases;
pub use super::recogniser::{Recognise, RecogniseError};
use crate::config::{self, Recogniser as Kind};
use crate::onnx::Runtime;
use std::collections::BTreeSet;
use std::io::Read as _;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The configured recogniser; `None` for `recogniser = "none"`.
/// `work` is where its grammar goes; `rt` runs Whisper.
pub fn from_config(
    c: &config::Voice,
    rt: &Runtime,
    phrases: &Phrases,
    work: &Path,
) -> Result<Option<Box<dyn Recognise>>, RecogniseError> {
    let limit = Duration::from_secs_f64(c.recognise_timeout_s);
    // What a daemon killed mid-run left behind: the person's words.
    let _ = std::fs::remove_file(work.join(UTTERANCE_FILE));
    Ok(match c.recogniser {
        Kind::None => None,
        Kind::Whisper => Some(Box::new(super::whisper::Whisper::load(
            rt,
            Path::new(&c.whisper_model),
            phrases,
            super::whisper::Tuning {
                margin: c.answer_margin,
                okay_margin: c.okay_margin,
                extra_words: c.answer_extra_words as usize,
            },
        )?)),
        Kind::Command => Some(Box::new(Program {
            argv: c.command.clone(),
            limit,
            name: "command".into(),
            rate: c.rate,
            work: work.to_owned(),
        })),
        Kind::Templates => Some(Box::new(super::templates::Templates::load(
            Path::new(&c.templates_dir),
            phrases,
            c.template_threshold,
        )?)),
        Kind::Pocketsphinx => {
            let grammar = work.join("voice-answers.jsgf");
            let dict = std::fs::read_to_string(&c.pocketsphinx_dict).map_err(|e| {
                RecogniseError::Setup(format!(
                    "voice.pocketsphinx_dict {}: {e} (Debian: apt install pocketsphinx pocketsphinx-en-us)",
                    c.pocketsphinx_dict
                ))
            })?;
            let known: BTreeSet<&str> = dict
                .lines()
                .filter_map(|l| l.split_whitespace().next())
                .collect();
            let text = jsgf(phrases, &known)?;
            std::fs::create_dir_all(work)
                .and_then(|()| std::fs::write(&grammar, text))
                .map_err(|e| RecogniseError::Setup(format!("{}: {e}", grammar.display())))?;
            Some(Box::new(Program {
                argv: pocketsphinx_argv(c, &grammar),
                limit,
                name: "pocketsphinx".into(),
                rate: c.rate,
                work: work.to_owned(),
            }))
        }
    })
}

fn pocketsphinx_argv(c: &config::Voice, grammar: &Path) -> Vec<String> {
    let g = grammar.display().to_string();
    [
        "pocketsphinx_continuous",
        "-hmm",
        &c.pocketsphinx_hmm,
        "-dict",
        &c.pocketsphinx_dict,
        "-jsgf",
        &g,
        "-samprate",
        &c.rate.to_string(),
        "-logfn",
        "/dev/null",
        "-infile",
    ]
    .map(str::to_owned)
    .to_vec()
}

/// Words that are no answer, for the grammar's other branch: the commonest
/// of spoken English and of a television's talk, so that most speech finds
/// a home that is not an answer.
const FILLERS: &[&str] = &[
    "a", "about", "after", "all", "am", "an", "and", "answer", "are", "as", "at", "back", "be",
    "because", "been", "but", "by", "can", "can't", "come", "could", "day", "did", "do", "don't",
    "down", "for", "from", "get", "go", "going", "good", "got", "had", "has", "have", "he", "her",
    "here", "him", "his", "how", "i", "if", "in", "is", "it", "just", "know", "like", "look",
    "make", "me", "more", "my", "new", "news", "night", "not", "now", "of", "on", "one", "or",
    "our", "out", "people", "right", "say", "see", "she", "show", "so", "some", "that", "the",
    "their", "them", "then", "there", "they", "think", "this", "time", "to", "today", "tonight",
    "up", "us", "want", "was", "we", "weather", "well", "were", "what", "when", "where", "which",
    "who", "will", "with", "would", "you", "your",
];

/// The JSGF grammar: an answer, or any run of other words. Every word must
/// be in the dictionary (PocketSphinx refuses the grammar otherwise).
fn jsgf(phrases: &Phrases, known: &BTreeSet<&str>) -> Result<String, RecogniseError> {
    let mut answers = Vec::new();
    let mut answer_words = BTreeSet::new();
    for p in phrases.vocabulary() {
        if let Some(w) = p.iter().find(|w| !known.contains(w.as_str())) {
            return Err(RecogniseError::Setup(format!(
                "voice: the word {w:?} (in {:?}) is not in the recogniser's dictionary",
                p.join(" ")
            )));
        }
        answer_words.extend(p.iter().map(String::as_str));
        answers.push(p.join(" "));
    }
    let others: Vec<&str> = FILLERS
        .iter()
        .copied()
        .filter(|w| known.contains(w) && !answer_words.contains(w))
        .collect();
    Ok(format!(
        "#JSGF V1.0;\ngrammar answers;\npublic <utterance> = <answer> | <other>+;\n<answer> = {};\n<other> = {};\n",
        answers.join(" | "),
        others.join(" | ")
    ))
}

/// The one utterance being recognised, in the state directory.
const UTTERANCE_FILE: &str = "voice-utterance.wav";

/// A child process per utterance: the path of a WAV of it (at `rate`,
/// written in `work` and deleted straight after) appended to `argv`, the
/// words read from its standard output.
struct Program {
    argv: Vec<String>,
    limit: Duration,
    name: String,
    rate: u32,
    work: std::path::PathBuf,
}

impl Recognise for Program {
    fn name(&self) -> &str {
        &self.name
    }

    fn recognise(&mut self, samples: &[i16]) -> Result<String, RecogniseError> {
        let pcm = if self.rate == 16000 {
            super::clip::upsample2(samples)
        } else {
            samples.to_vec()
        };
        let file = self.work.join(UTTERANCE_FILE);
        std::fs::write(&file, super::clip::wav(&pcm, self.rate))
            .map_err(|e| RecogniseError::Setup(format!("{}: {e}", file.display())))?;
        let words = self.run(&file);
        let _ = std::fs::remove_file(&file);
        words
    }
}

impl Program {
    fn run(&mut self, wav: &Path) -> Result<String, RecogniseError> {
        use std::os::unix::process::CommandExt as _;
        let program = self.argv.first().cloned().unwrap_or_default();
        let mut child = Command::new(&program)
            .args(self.argv.get(1..).unwrap_or_default())
            .arg(wav)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            // A group of its own: a wrapper script's children are stopped
            // with it.
            .process_group(0)
            .spawn()
            .map_err(|source| RecogniseError::Spawn {
                program: program.clone(),
                source,
            })?;
        let mut stdout = child.stdout.take();
        let (tx, rx) = std::sync::mpsc::sync_channel(1);
        std::thread::spawn(move || {
            let mut bytes = Vec::new();
            if let Some(o) = stdout.as_mut() {
                // Bounded: a few lines of words, never a flood.
                let _ = o.take(64 * 1024).read_to_end(&mut bytes);
            }
            let _ = tx.send(String::from_utf8_lossy(&bytes).into_owned());
        });
        let stop = |child: &mut std::process::Child| {
            // The group the child leads (process_group(0) above).
            let _ = rustix::process::kill_process_group(
                rustix::process::Pid::from_child(child),
                rustix::process::Signal::KILL,
            );
            let _ = child.kill();
            let _ = child.wait();
        };
        let t0 = Instant::now();
        let status = loop {
            match child.try_wait() {
                Ok(Some(s)) => break s,
                Ok(None) if t0.elapsed() < self.limit => {
                    std::thread::sleep(Duration::from_millis(5))
                }
                _ => {
                    stop(&mut child);
                    return Err(RecogniseError::Timeout {
                        program,
                        limit: self.limit,
                    });
                }
            }
        };
        // Its output ends when the last holder of the pipe exits: something
        // it left running must not hold the listener.
        let left = self
            .limit
            .saturating_sub(t0.elapsed())
            .max(Duration::from_millis(100));
        let Ok(out) = rx.recv_timeout(left) else {
            stop(&mut child);
            return Err(RecogniseError::Timeout {
                program,
                limit: self.limit,
            });
        };
        if !status.success() {
            return Err(RecogniseError::Failed {
                program,
                status: status.to_string(),
            });
        }
        // Every line, joined: PocketSphinx prints one hypothesis per stretch
        // of speech it found in the file.
        Ok(out
            .lines()
            .map(str::trim)
            .filter(|l| !l.is_empty())
            .collect::<Vec<_>>()
            .join(" "))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grammar_has_every_answer_and_no_answer_word_among_the_others() {
        let c = config::Voice::default();
        let p = Phrases::new(&c.help, &c.okay);
        let dict = [
            "help", "me", "no", "call", "someone", "i'm", "okay", "fine", "yes", "yeah", "the",
            "a", "news",
        ];
        let known: BTreeSet<&str> = dict.into_iter().collect();
        let g = jsgf(&p, &known).unwrap();
        assert!(
            g.contains(
                "<answer> = help | help me | no | call someone | i'm okay | i'm fine | yes | yeah;"
            ),
            "{g}"
        );
        assert!(g.contains("<other> = a | news | the;"), "{g}");
        let missing: BTreeSet<&str> = dict[1..].iter().copied().collect();
        let e = jsgf(&p, &missing).unwrap_err().to_string();
        assert!(e.contains("\"help\""), "{e}");
    }

    #[test]
    fn a_program_that_hangs_is_stopped_and_its_words_are_read() {
        let dir = tempfile::tempdir().unwrap();
        let program = |script: &str, limit_ms| Program {
            argv: vec!["sh".into(), "-c".into(), script.into(), "sh".into()],
            limit: Duration::from_millis(limit_ms),
            name: "t".into(),
            rate: 16000,
            work: dir.path().to_owned(),
        };
        // The WAV it is given is the utterance, at the configured rate.
        let mut echo = program(
            "echo progress; test $(stat -c %s \"$1\") = 3244 && echo 'help me'",
            5000,
        );
        assert_eq!(echo.recognise(&[7; 800]).unwrap(), "progress help me");
        assert!(
            !dir.path().join("voice-utterance.wav").exists(),
            "deleted after"
        );
        let mut hang = program("sleep 30", 200);
        assert!(matches!(
            hang.recognise(&[0; 80]),
            Err(RecogniseError::Timeout { .. })
        ));
        let mut failing = program("exit 3", 5000);
        assert!(matches!(
            failing.recognise(&[0; 80]),
            Err(RecogniseError::Failed { .. })
        ));
        let mut missing = program("", 1000);
        missing.argv = vec!["/nonexistent/recogniser".into()];
        assert!(matches!(
            missing.recognise(&[0; 80]),
            Err(RecogniseError::Spawn { .. })
        ));
        missing.argv = vec![];
        assert!(matches!(
            missing.recognise(&[0; 80]),
            Err(RecogniseError::Spawn { .. })
        ));

        // One byte that is no UTF-8 costs that byte, not the words.
        let mut latin1 = program("printf 'help me \\351t\\351\\n'", 5000);
        assert_eq!(
            latin1.recognise(&[0; 80]).unwrap(),
            "help me \u{fffd}t\u{fffd}"
        );

        // A wrapper that exits and leaves a child of its own holding the
        // output: the listener is back within the limit, the child stopped.
        let pid = dir.path().join("grandchild.pid");
        let script = format!("sleep 30 & echo $! > {}; exit 0", pid.display());
        let mut wrapper = program(&script, 300);
        let t0 = Instant::now();
        assert!(matches!(
            wrapper.recognise(&[0; 80]),
            Err(RecogniseError::Timeout { .. })
        ));
        assert!(t0.elapsed() < Duration::from_secs(5), "{:?}", t0.elapsed());
        let grandchild: i32 = std::fs::read_to_string(&pid)
            .unwrap()
            .trim()
            .parse()
            .unwrap();
        let gone = (0..100).any(|_| {
            // Reaped by init or a zombie for a moment: either way not sleeping.
            let state =
                std::fs::read_to_string(format!("/proc/{grandchild}/stat")).unwrap_or_default();
            let dead = state.is_empty() || state.contains(") Z ");
            if !dead {
                std::thread::sleep(Duration::from_millis(20));
            }
            dead
        });
        assert!(gone, "the wrapper's child still runs");
    }
}
