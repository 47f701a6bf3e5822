//! Caregiver alerts that are never lost, and calling until somebody is
//! there. The modules form layers, each using only those above it:
//!
//! - `sign`, `payload`, `ack`: Standard Webhooks signing, the JSON body,
//!   the vocabulary of acknowledgements;
//! - `outbox`: what is owed, in SQLite, and `nuni alerts`;
//! - `ladder`: the escalation ladder's schedule and its outbox queries;
//! - `ntfy`: the reply button and its topic's follower;
//! - `target`: where alerts go and the delivery policy;
//! - `post`: one message, one HTTP request, and what its answer means;
//! - `sender`: the task that delivers what the outbox owes;
//! - `pushover`: receipts asked about and cancelled;
//! - `climb`: the task that keeps calling until somebody is there.

pub mod ack;
pub mod climb;
pub mod ladder;
pub mod ntfy;
pub mod outbox;
pub mod payload;
pub mod post;
pub mod pushover;
pub mod sender;
pub mod sign;
pub mod target;

pub use outbox::{Outbox, render};
pub use payload::body_with_voice;
#[cfg(any(test, feature = "internals"))]
pub use {
    outbox::{Delivery, DeliveryState, Due},
    payload::body,
};
