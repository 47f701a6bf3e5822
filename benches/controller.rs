//! Controller cost: the pure machine per event, and the tokio driver's
//! event-to-action latency. `cargo bench --bench controller`.
//!
//! A bench binary rather than criterion: two numbers, no plotting, and it
//! builds in seconds on the 2-core development machines.

mod support;
use support::summary;

use chrono::Utc;
use nuni::clock::SystemClock;
use nuni::controller::driver;
use nuni::controller::{Controller, ControllerConfig, Event, Now, ResponseSource};
use nuni::cue::{CuePath, DistressCue};
use std::hint::black_box;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// One answered and one silent episode, with deadlines, as events.
fn episode_pair(c: &mut Controller, t0: Duration) -> usize {
    let wall = Utc::now();
    let at = |ms: u64| Now {
        mono: t0 + Duration::from_millis(ms),
        wall,
    };
    let cue = Event::Cue {
        cue: DistressCue::Staggering,
        path: CuePath::Pose,
    };
    let mut n = 0;
    let mut feed = |c: &mut Controller, ms: u64, e: Event| {
        n += black_box(c.handle(at(ms), e)).len();
    };
    feed(c, 0, Event::PersonPresent);
    feed(c, 0, cue.clone());
    feed(c, 2_500, Event::DeadlineReached);
    feed(
        c,
        4_000,
        Event::Response {
            source: ResponseSource::Button,
        },
    );
    feed(c, 6_000, Event::DeadlineReached);
    feed(c, 100_000, cue);
    for ms in [102_500, 110_500, 113_000, 121_000] {
        feed(c, ms, Event::DeadlineReached);
    }
    feed(c, 122_000, Event::CaregiverAck);
    n
}

fn main() {
    // `cargo bench` passes --bench; `cargo test --all-targets` runs this
    // binary without it, and then a short smoke run is enough.
    let full = std::env::args().any(|a| a == "--bench");
    let rounds: u32 = if full { 200_000 } else { 200 };
    let samples = if full { 50_000 } else { 100 };
    let mut c = Controller::new(
        ControllerConfig::default(),
        Now {
            mono: Duration::ZERO,
            wall: Utc::now(),
        },
        1,
    );
    let mut actions = 0;
    let start = Instant::now();
    for i in 0..rounds {
        actions += episode_pair(&mut c, Duration::from_secs(200) * i);
    }
    let el = start.elapsed();
    let events = rounds as f64 * 11.0;
    println!(
        "pure controller: {:.0} ns/event ({} events, {} actions, {:.2} s)",
        el.as_nanos() as f64 / events,
        events,
        actions,
        el.as_secs_f64()
    );

    let rt = support::runtime();
    rt.block_on(async {
        let shutdown = tokio_util::sync::CancellationToken::new();
        let mut s = driver::spawn(
            ControllerConfig::default(),
            Arc::new(SystemClock::new()),
            1,
            shutdown.clone(),
        );
        let mut lat = Vec::with_capacity(samples);
        // An answer while idle yields exactly one action (its record), so
        // each round trip is one event in and one action out.
        let answer = Event::Response {
            source: ResponseSource::Api,
        };
        for _ in 0..samples {
            let t = Instant::now();
            s.handle.send(answer.clone()).await.unwrap();
            s.outputs.recv().await.unwrap();
            lat.push(t.elapsed());
        }
        summary("driver event -> action", lat);
        shutdown.cancel();
    });
}
