//! Acknowledgements: who said they are coming, which ladder they answered,
//! what came of it, and what the climber hears (from the API, the signed
//! callback, ntfy's stream, the dispatcher).

use chrono::{DateTime, Utc};
use tokio::sync::oneshot;

/// Who acknowledged, as stored.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct Acked {
    pub by: String,
    pub via: String,
    pub at: DateTime<Utc>,
}

/// Which ladder an acknowledgement is for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Which {
    /// The alert of this id (any of its messages' ids names it).
    Alert(String),
    /// The episode's (the controller was acknowledged from elsewhere).
    Episode(u64),
    /// The newest one calling (an acknowledgement that names nothing).
    Newest,
}

/// What an acknowledgement came to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum AckOutcome {
    /// Taken: the ladder stops calling; these were reached and are told.
    Taken {
        alert_id: String,
        episode: u64,
        reached: Vec<String>,
    },
    /// Someone acknowledged it before.
    Already(Acked),
    /// No such alert climbing (over, or never had a ladder).
    NotClimbing,
    /// This callback id was seen before.
    Replayed,
}

pub type Reply = oneshot::Sender<Result<AckOutcome, String>>;

/// What the climber hears.
#[derive(Debug)]
pub enum Signal {
    /// An acknowledgement; `callback_id` is taken once only.
    Ack {
        which: Which,
        by: String,
        via: String,
        callback_id: Option<String>,
        reply: Option<Reply>,
    },
    /// The person answered deliberately after the alert (`how`: the
    /// bedside button, the API).
    Answered { episode: u64, how: &'static str },
    /// A second, moving person came into view or left (the controller's
    /// company rule).
    Company { present: bool },
    /// The person is up again (standing a while), or down again.
    PersonUp { up: bool },
}
