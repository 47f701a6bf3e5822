//! Hearing the answer (docs/voice.md): the person's voice in
//! the answer windows.
//!
//! Audio comes from the camera stream's own track (decoded on the source's
//! thread, [`tap`]) or an ALSA microphone ([`alsa`]), as 8 kHz mono. The
//! listener ([`listen`], a thread of its own) runs Silero's voice-activity
//! model ([`vad`]) only while an answer window is open, cuts the speech
//! into utterances ([`segment`]), asks a recogniser what was said
//! ([`recognise`]: PocketSphinx, or a program the installer provides), and
//! hands the controller a [`Heard`]. The controller's policy is asymmetric
//! (a false "I'm okay" is the dangerous error); the recordings of the
//! windows go with the alert ([`clip`]) and are kept only with an episode.

pub mod alsa;
pub mod clip;
pub mod listen;
pub mod recognise;
mod recogniser;
pub mod segment;
mod start;
pub mod store;
pub mod templates;
#[cfg(any(test, feature = "internals"))]
pub mod trial;
pub mod vad;
pub mod whisper;

pub use crate::controller::Heard;
pub use start::{Edge, Prepared, Started};

/// The rate everything after decoding works at: the camera's own (G.711 is
/// 8 kHz), and one of the two Silero runs at.
pub const RATE: u32 = 8000;

pub use crate::phrase::words;

/// The answers nuni listens for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Phrases {
    help: Vec<Vec<String>>,
    okay: Vec<Vec<String>>,
}

impl Phrases {
    pub fn new(help: &[String], okay: &[String]) -> Phrases {
        let each = |l: &[String]| {
            l.iter()
                .map(|p| words(p))
                .filter(|w| !w.is_empty())
                .collect()
        };
        Phrases {
            help: each(help),
            okay: each(okay),
        }
    }

    pub fn help(&self) -> &[Vec<String>] {
        &self.help
    }

    pub fn okay(&self) -> &[Vec<String>] {
        &self.okay
    }

    /// Every word of every phrase (the recogniser's grammar).
    pub fn vocabulary(&self) -> Vec<&[String]> {
        self.help
            .iter()
            .chain(&self.okay)
            .map(Vec::as_slice)
            .collect()
    }

    /// What `text` (the recogniser's words) means. "Help" wins over
    /// "okay": "no, I'm not okay" must never stand anything down.
    pub fn classify(&self, text: &str) -> Heard {
        let heard = words(text);
        let said =
            |phrases: &[Vec<String>]| phrases.iter().any(|p| crate::phrase::contains(&heard, p));
        let words = heard.join(" ");
        if said(&self.help) {
            Heard::Help { words }
        } else if said(&self.okay) && !negated(&heard) {
            Heard::Okay { words }
        } else {
            Heard::Speech { words }
        }
    }
}

/// "not okay", "I'm not fine", "yes I couldn't get up": a negation
/// anywhere makes an "okay" speech.
fn negated(words: &[String]) -> bool {
    words.iter().any(|w| {
        w.ends_with("n't")
            || matches!(
                w.as_str(),
                "not" | "cannot" | "never" | "nothing" | "nobody"
            )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn phrases() -> Phrases {
        let c = crate::config::Voice::default();
        Phrases::new(&c.help, &c.okay)
    }

    #[test]
    fn help_is_heard_inside_other_words_and_wins_over_okay() {
        let p = phrases();
        assert!(matches!(p.classify("a help me"), Heard::Help { .. }));
        assert!(matches!(p.classify("no I'm okay"), Heard::Help { .. }));
        assert!(matches!(
            p.classify("Please, CALL someone!"),
            Heard::Help { .. }
        ));
        assert_eq!(
            p.classify("helpful"),
            Heard::Speech {
                words: "helpful".into()
            }
        );
    }

    #[test]
    fn okay_needs_the_whole_phrase_and_no_negation() {
        let p = phrases();
        assert!(matches!(p.classify("i'm okay"), Heard::Okay { .. }));
        assert!(matches!(p.classify("I’m ok"), Heard::Okay { .. }));
        assert!(matches!(p.classify("yes"), Heard::Okay { .. }));
        assert!(matches!(p.classify("okay"), Heard::Speech { .. }));
        assert!(matches!(p.classify("i'm not okay"), Heard::Speech { .. }));
        assert!(matches!(
            p.classify("yes i can't get up"),
            Heard::Speech { .. }
        ));
        for said in [
            "yes I couldn't get up",
            "yes I cannot move",
            "I’m fine I didn’t",
            "yes it won't stop",
        ] {
            assert!(matches!(p.classify(said), Heard::Speech { .. }), "{said}");
        }
        assert!(matches!(p.classify(""), Heard::Speech { .. }));
    }
}
