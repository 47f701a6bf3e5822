//! What every recogniser is, whichever is configured: one utterance in,
//! the words it heard out, or why not.

use super::{Heard, Phrases};
use std::time::Duration;

#[derive(Debug, thiserror::Error)]
pub enum RecogniseError {
    #[error("cannot run {program}: {source}")]
    Spawn {
        program: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{program} took longer than {limit:?}; stopped")]
    Timeout { program: String, limit: Duration },
    #[error("{program} failed ({status})")]
    Failed { program: String, status: String },
    #[error("{0}")]
    Setup(String),
    #[error("the speech model failed: {0}")]
    Model(String),
}

/// One utterance (8 kHz mono) in, the words heard out.
pub trait Recognise: Send {
    fn recognise(&mut self, samples: &[i16]) -> Result<String, RecogniseError>;
    /// What the utterance means. A recogniser that only writes words
    /// leaves it to the phrases' words; one that can score the answers
    /// decides itself.
    fn hear(&mut self, samples: &[i16], phrases: &Phrases) -> Result<Heard, RecogniseError> {
        self.recognise(samples).map(|w| phrases.classify(&w))
    }
    /// For the log: which recogniser.
    fn name(&self) -> &str;
}
