//! The behaviour executor between a real controller driver and the Tapo
//! emulator: what a conversation looks like on the camera, privacy, and a
//! dead camera that costs the controller nothing.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use chrono::{TimeZone, Utc};
use nuni::camera::executor::CameraCounters as Metrics;
use nuni::camera::executor::{self, BehaviourTx, CameraHealth};
use nuni::camera::follow::{FollowSettings, Hours, SweepSettings};
use nuni::camera::ptz::Ptz;
use nuni::camera::recipe::Recipes;
use nuni::camera::tapo::{LoginKind, Tapo, TapoConfig};
use nuni::clock::TokioClock;
use nuni::controller::driver;
use nuni::controller::{Action, ControllerConfig, Event, ResponseSource, State};
use nuni::cue::{CuePath, DistressCue};
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;

use crate::tapo_emu::{Config, Emulator, Login};
use crate::until;

pub(crate) const PW: &str = "cloud-Pass-123";

pub(crate) fn recipes() -> Recipes {
    Recipes {
        home: "home".into(),
        wall: "wall".into(),
        nod: 5.0,
        double_take: 10.0,
        lean: 4.0,
        pause: Duration::from_millis(20),
        reassure_every: Duration::from_secs(3600),
        retry: nuni::backoff::Backoff {
            initial: Duration::from_millis(50),
            max: Duration::from_millis(200),
        },
        // Quick, as the emulator's motor is instant; no sweep unless a test
        // asks for one.
        follow: FollowSettings {
            on: true,
            hfov_deg: 100.0,
            vfov_deg: 56.0,
            dead_band: 1.0 / 3.0,
            gain: 0.7,
            max_step_deg: 20.0,
            min_interval: Duration::from_millis(100),
            speed_deg_s: 1000.0,
            settle: Duration::from_millis(30),
            max_age: Duration::from_secs(1),
            pan_limit_deg: 170.0,
            tilt_limit_deg: 30.0,
        },
        sweep: SweepSettings {
            on: false,
            after: Duration::from_millis(300),
            range_deg: 20.0,
            step_deg: 10.0,
            step_every: Duration::from_millis(100),
            pause: Duration::from_millis(200),
            hours: Hours::ANY,
        },
    }
}

/// An ONVIF emulator (user "u", password "p") and our client for it.
pub(crate) async fn onvif() -> (crate::onvif_emu::OnvifEmulator, Ptz) {
    use nuni::camera::onvif::{Onvif, OnvifConfig};
    let emu = crate::onvif_emu::OnvifEmulator::start("u", "p", chrono::Duration::zero()).await;
    let ptz = Ptz::Onvif(Arc::new(
        Onvif::new(OnvifConfig {
            host: "127.0.0.1".into(),
            port: emu.addr.port(),
            username: "u".into(),
            password: "p".into(),
            profile: None,
            timeout: Duration::from_secs(5),
        })
        .unwrap(),
    ));
    (emu, ptz)
}

pub(crate) fn tapo(port: u16, timeout: Duration) -> Ptz {
    Ptz::Tapo(Arc::new(
        Tapo::new(TapoConfig {
            host: "127.0.0.1".into(),
            port,
            username: "admin".into(),
            password: PW.into(),
            login: Some(LoginKind::Secure),
            timeout,
        })
        .unwrap(),
    ))
}

/// An emulator with "home" (id 1, straight ahead) and "wall" (id 2).
pub(crate) async fn camera() -> Emulator {
    let emu = Emulator::start(Config::new(Login::Secure, PW)).await;
    emu.dev().presets = vec![
        ("1".into(), "home".into(), 0.0, 0.0),
        ("2".into(), "wall".into(), 170.0, 0.0),
    ];
    emu
}

/// An executor on `ptz`, on the system clock, running: its slot and task.
fn start(
    ptz: Ptz,
    recipes: Recipes,
    health: Arc<CameraHealth>,
    metrics: Arc<Metrics>,
) -> (BehaviourTx, tokio::task::JoinHandle<()>) {
    let clock = Arc::new(nuni::clock::SystemClock::new());
    let (tx, exec) = executor::channel(executor::Parts {
        ptz,
        recipes,
        health,
        metrics,
        clock,
        bearings: None,
    });
    (tx, tokio::spawn(exec.run()))
}

/// The control calls that change something, as "method args".
pub(crate) fn commands(emu: &Emulator) -> Vec<String> {
    emu.dev()
        .calls
        .iter()
        .filter_map(|c| {
            let p = &c.params;
            Some(match c.method.as_str() {
                "motorMove" => format!(
                    "move {},{}",
                    p["motor"]["move"]["x_coord"].as_str()?,
                    p["motor"]["move"]["y_coord"].as_str()?
                ),
                "motorMoveToPreset" => {
                    format!("preset {}", p["preset"]["goto_preset"]["id"].as_str()?)
                }
                "setLensMaskConfig" => format!(
                    "mask {}",
                    p["lens_mask"]["lens_mask_info"]["enabled"].as_str()?
                ),
                _ => return None,
            })
        })
        .collect()
}

/// A controller whose behaviours go to `tx`, as the daemon's dispatcher
/// does; returns the driver handle and the outputs seen (with the moment).
fn controller(
    cfg: ControllerConfig,
    tx: BehaviourTx,
    stop: CancellationToken,
) -> (
    driver::DriverHandle,
    tokio::task::JoinHandle<Vec<(Instant, Action)>>,
) {
    let wall = Arc::new(TokioClock::new(
        Utc.with_ymd_and_hms(2026, 1, 1, 3, 0, 0).unwrap(),
    ));
    let driver::Spawned {
        handle,
        mut outputs,
        ..
    } = driver::spawn(cfg, wall, 1, stop);
    let seen = tokio::spawn(async move {
        let mut seen = Vec::new();
        while let Some(out) = outputs.recv().await {
            if let Action::Behave { behaviour } = &out.action {
                tx.send(*behaviour);
            }
            seen.push((Instant::now(), out.action));
        }
        seen
    });
    (handle, seen)
}

fn quick() -> ControllerConfig {
    let mut cfg = ControllerConfig::default();
    cfg.timings.ask = Duration::from_millis(300);
    cfg.timings.wait = Duration::from_secs(2);
    cfg.timings.standdown = Duration::from_millis(300);
    cfg.timings.privacy = Duration::from_millis(1500);
    cfg
}

#[tokio::test]
async fn an_answered_episode_on_the_camera() {
    let emu = camera().await;
    let health = Arc::new(CameraHealth::default());
    let metrics = Arc::new(Metrics::default());
    let (tx, _exec) = start(
        tapo(emu.port(), Duration::from_secs(5)),
        recipes(),
        health.clone(),
        metrics.clone(),
    );
    let stop = CancellationToken::new();
    let (h, _seen) = controller(quick(), tx, stop.clone());

    h.send(Event::PersonPresent).await.unwrap();
    // Greeting nod, then the lean-in.
    until("attending", || commands(&emu).len() >= 3).await;
    h.send(Event::Cue {
        cue: DistressCue::ClutchingChest,
        path: CuePath::Pose,
    })
    .await
    .unwrap();
    // The double-take; the lean is already held, so nothing more.
    until("hesitation", || commands(&emu).len() >= 5).await;
    until("wait window", || h.view().borrow().state == State::Wait1).await;
    h.send(Event::Response {
        source: ResponseSource::Button,
    })
    .await
    .unwrap();
    until("home again", || {
        commands(&emu).iter().filter(|c| *c == "preset 1").count() >= 1
    })
    .await;
    until("stand-down over", || {
        h.view().borrow().state == State::Attend
    })
    .await;
    // Long enough for a stray move to show (moves come 130 ms apart).
    tokio::time::sleep(Duration::from_millis(1_000)).await;

    assert_eq!(
        commands(&emu),
        [
            // Attending: nod (down, up), lean in.
            "move 0,-5",
            "move 0,5",
            "move 0,-4",
            // Hesitation then ask: pan away and back; the lean is kept.
            "move 10,0",
            "move -10,0",
            // Stand-down: a single nod from the lean, then home.
            "move 0,-5",
            "move 0,5",
            "preset 1",
            // The person is still there: attending again (nod, lean in).
            "move 0,-5",
            "move 0,5",
            "move 0,-4",
        ]
    );
    {
        let d = emu.dev();
        assert_eq!((d.pan, d.tilt), (0.0, -4.0), "home, leaning in");
        assert!(
            d.calls.iter().all(|c| c.error_code == 0),
            "no command was refused"
        );
    }
    until("all replies counted", || metrics.commands.get() == 11).await;
    until("healthy", || health.ok.load(Ordering::Relaxed)).await;
    assert_eq!(metrics.failures.get(), 0);
    stop.cancel();
}

#[tokio::test]
async fn privacy_faces_the_wall_masks_the_lens_and_holds_still_until_it_ends() {
    let emu = camera().await;
    let health = Arc::new(CameraHealth::default());
    let (tx, _exec) = start(
        tapo(emu.port(), Duration::from_secs(5)),
        recipes(),
        health.clone(),
        Arc::new(Metrics::default()),
    );
    let stop = CancellationToken::new();
    let (h, _seen) = controller(quick(), tx.clone(), stop.clone());

    h.send(Event::PrivacyGesture).await.unwrap();
    until("lens mask on", || emu.dev().lens_mask).await;
    assert_eq!(
        commands(&emu),
        ["preset 2", "mask on"],
        "wall first, then the lid"
    );
    until("health shows privacy", || health.privacy() == Some(true)).await;
    // While private nothing moves the motor: the controller sends nothing,
    // and a repeated privacy behaviour (straight to the executor) finds
    // the mask on and skips the wall move.
    tx.send(nuni::controller::Behaviour::Privacy);
    h.send(Event::PersonPresent).await.unwrap();
    h.send(Event::Cue {
        cue: DistressCue::Headache,
        path: CuePath::Pose,
    })
    .await
    .unwrap();
    // Long enough for a move the mask must stop to have been tried.
    tokio::time::sleep(Duration::from_millis(1_000)).await;
    assert!(emu.dev().lens_mask);
    assert_eq!(commands(&emu), ["preset 2", "mask on"]);
    assert!(
        emu.dev().calls.iter().all(|c| c.error_code != -64324),
        "no motor command was refused by the mask"
    );

    // The privacy timeout: lid open first, then home.
    until("privacy over", || !emu.dev().lens_mask).await;
    until("home", || commands(&emu).len() >= 4).await;
    assert_eq!(
        &commands(&emu)[..4],
        ["preset 2", "mask on", "mask off", "preset 1"]
    );
    stop.cancel();
}

#[tokio::test]
async fn a_mask_found_on_at_start_is_lifted_before_any_motion() {
    let emu = camera().await;
    emu.dev().lens_mask = true;
    let (tx, _exec) = start(
        tapo(emu.port(), Duration::from_secs(5)),
        recipes(),
        Arc::new(CameraHealth::default()),
        Arc::new(Metrics::default()),
    );
    tx.send(nuni::controller::Behaviour::Attending);
    until("attending done", || commands(&emu).len() >= 5).await;
    assert_eq!(
        commands(&emu),
        ["mask off", "preset 1", "move 0,-5", "move 0,5", "move 0,-4"]
    );
}

#[tokio::test]
async fn a_newer_behaviour_supersedes_a_pending_one() {
    let emu = camera().await;
    let mut r = recipes();
    r.pause = Duration::from_millis(400);
    let (tx, _exec) = start(
        tapo(emu.port(), Duration::from_secs(5)),
        r,
        Arc::new(CameraHealth::default()),
        Arc::new(Metrics::default()),
    );
    tx.send(nuni::controller::Behaviour::Attending);
    until("nod", || commands(&emu).len() >= 2).await;
    // Mid-recipe (in the pause before the lean), two newer ones arrive;
    // only the newest runs, and the lean never happens.
    tx.send(nuni::controller::Behaviour::HesitateThenAsk);
    tx.send(nuni::controller::Behaviour::Privacy);
    until("mask", || emu.dev().lens_mask).await;
    assert_eq!(
        commands(&emu),
        ["move 0,-5", "move 0,5", "preset 2", "mask on"]
    );
}

/// A camera that accepts connections and never answers: every command
/// hangs until its timeout. The controller's timings are exactly those of
/// a daemon with no camera at all.
#[tokio::test(start_paused = true)]
async fn a_dead_camera_does_not_delay_the_controller_by_a_tick() {
    let hole = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let port = hole.local_addr().unwrap().port();
    let _keep = tokio::spawn(async move {
        let mut held = Vec::new();
        while let Ok((s, _)) = hole.accept().await {
            held.push(s);
        }
    });
    let health = Arc::new(CameraHealth::default());
    let metrics = Arc::new(Metrics::default());
    let (tx, _exec) = start(
        tapo(port, Duration::from_secs(5)),
        recipes(),
        health.clone(),
        metrics.clone(),
    );
    let stop = CancellationToken::new();
    let (h, seen) = controller(ControllerConfig::default(), tx, stop.clone());

    let t0 = Instant::now();
    h.send(Event::PersonPresent).await.unwrap();
    h.send(Event::Cue {
        cue: DistressCue::PossibleCollapse,
        path: CuePath::Pose,
    })
    .await
    .unwrap();
    tokio::time::sleep(Duration::from_secs(40)).await;
    stop.cancel();
    drop(h);
    let seen = seen.await.unwrap();

    let at = |want: State| {
        seen.iter()
            .find(|(_, a)| matches!(a, Action::Transition { to, .. } if *to == want))
            .map(|(t, _)| *t - t0)
            .unwrap_or_else(|| panic!("never entered {want:?}"))
    };
    assert_eq!(at(State::Ask1), Duration::ZERO);
    assert_eq!(at(State::Wait1), Duration::from_millis(2500));
    assert_eq!(at(State::Ask2), Duration::from_millis(10_500));
    assert_eq!(at(State::Wait2), Duration::from_millis(13_000));
    let alert = seen
        .iter()
        .find(|(_, a)| matches!(a, Action::PublishAlert { .. }))
        .map(|(t, _)| *t - t0)
        .expect("an alert");
    assert_eq!(alert, Duration::from_secs(21));
    // Meanwhile the executor kept failing, counted it and said why.
    assert!(metrics.failures.get() >= 2);
    assert!(!health.ok.load(Ordering::Relaxed));
    // First the timeouts, then the login breaker holding back (each
    // unanswered login counts towards the camera's lockout).
    let problem = health.problem().unwrap_or_default();
    assert!(
        problem.contains("no answer") || problem.contains("holds back logins"),
        "{problem}"
    );
}

/// The mask was turned on behind the executor's back (the Tapo app): the
/// first refused motion makes it read the mask again, lift it, go home
/// (the app may have turned it) and then do what it was asked.
#[tokio::test]
async fn a_mask_set_in_the_app_is_noticed_from_the_refusal() {
    let emu = camera().await;
    let (tx, _exec) = start(
        tapo(emu.port(), Duration::from_secs(5)),
        recipes(),
        Arc::new(CameraHealth::default()),
        Arc::new(Metrics::default()),
    );
    tx.send(nuni::controller::Behaviour::Ambient);
    until("home", || !commands(&emu).is_empty()).await;
    emu.dev().lens_mask = true;
    tx.send(nuni::controller::Behaviour::Attending);
    until("attending done", || commands(&emu).len() >= 7).await;
    // The refused nod is on the camera's log (refused there), then the
    // mask is lifted and the whole recipe runs.
    assert_eq!(
        commands(&emu),
        [
            "preset 1",
            "move 0,-5",
            "mask off",
            "preset 1",
            "move 0,-5",
            "move 0,5",
            "move 0,-4"
        ]
    );
    assert_eq!(
        emu.dev()
            .calls
            .iter()
            .filter(|c| c.error_code == -64324)
            .count(),
        1
    );
}

/// ONVIF has no lens mask: privacy turns to the wall, warns once, and
/// counts no failure for the missing mask.
#[tokio::test]
async fn onvif_privacy_faces_the_wall_without_failing() {
    let (emu, ptz) = onvif().await;
    let health = Arc::new(CameraHealth::default());
    let metrics = Arc::new(Metrics::default());
    let (tx, _exec) = start(ptz, recipes(), health.clone(), metrics.clone());
    tx.send(nuni::controller::Behaviour::Privacy);
    until("healthy", || health.ok.load(Ordering::Relaxed)).await;
    assert_eq!(emu.ptz().pan, 0.9, "the emulator's wall preset");
    assert_eq!(metrics.failures.get(), 0);
    // Leaving the wall goes home first; this camera has no "home" preset,
    // which is a named, counted failure.
    tx.send(nuni::controller::Behaviour::Waiting);
    until("failure", || metrics.failures.get() > 0).await;
    assert!(
        health
            .problem()
            .unwrap()
            .contains("no preset named \"home\"")
    );
}
