//! The behaviour executor: Table IV behaviours from the controller become
//! PTZ recipes on the camera, in a task of its own.
//!
//! The hand-off is a `watch` slot, not a queue: the controller (through the
//! dispatcher) overwrites it and never waits, and a newer behaviour
//! supersedes one still pending. A recipe in progress is abandoned at the
//! next step boundary when a newer one arrives, so the camera follows the
//! conversation instead of replaying its past. A camera that is slow or
//! down therefore costs the controller nothing; failures are logged once
//! per outage, counted, and retried with backoff while the behaviour is
//! still the current one.
//!
//! Two invariants live at one choke point ([`Exec::step`]): no motor
//! command while the lens mask is on, and privacy entry is "wall pose,
//! then mask on" while leaving is "mask off, then home".
//!
//! Between recipes the executor holds the behaviour: it follows the person
//! from perception's bearings (attending, asking, waiting, staying; see
//! [`super::follow`]), nods slowly while staying, and sweeps the room when
//! nobody has been in view for a while. A recipe has the motor to itself:
//! bearings wait, and those captured while it moved the camera are dropped.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::clock::SharedClock;
use tokio::sync::watch;
use tracing::{debug, info, warn};

use super::follow::{Bearing, Decision, Follow, Hold, Sweep};
use super::ptz::{CameraError, Ptz};
use super::recipe::{Recipes, Step, recipe};
use crate::controller::Behaviour;
use crate::metrics::{Counted, Registry, register_counters};
use prometheus_client::metrics::counter::Counter;

/// Where perception's bearings arrive: newest only, like behaviours.
pub type BearingRx = watch::Receiver<Option<Bearing>>;

/// A preset move to a pose whose distance from here is unknown (the wall)
/// is taken as this far, to know when frames show the new view.
const UNKNOWN_TURN_DEG: f64 = 180.0;

/// What the rest of the daemon can see of the camera.
#[derive(Debug, Default)]
pub struct CameraHealth {
    /// The last behaviour went through (meaningful once `known`).
    pub ok: AtomicBool,
    known: AtomicBool,
    /// 0 unknown, 1 off, 2 on.
    privacy: AtomicU8,
    problem: Mutex<Option<String>>,
    behaviour: Mutex<Option<Behaviour>>,
    /// Where the camera points, degrees (pan, tilt) from home, as dead
    /// reckoned...
    aim: Mutex<(f64, f64)>,
    /// ...unless it is turned to the wall.
    walled: AtomicBool,
}

impl CameraHealth {
    /// Where the camera points: degrees (pan, tilt) from home, dead
    /// reckoned from the moves made (home before the first). `None` while
    /// it is turned to the wall, where nothing in view is the room.
    pub fn aim(&self) -> Option<(f64, f64)> {
        if self.walled.load(Ordering::Relaxed) {
            return None;
        }
        self.aim.lock().ok().map(|a| *a)
    }

    fn set_aim(&self, aim: Option<(f64, f64)>) {
        self.walled.store(aim.is_none(), Ordering::Relaxed);
        if let (Some(to), Ok(mut a)) = (aim, self.aim.lock()) {
            *a = to;
        }
    }

    pub fn privacy(&self) -> Option<bool> {
        match self.privacy.load(Ordering::Relaxed) {
            1 => Some(false),
            2 => Some(true),
            _ => None,
        }
    }

    pub fn problem(&self) -> Option<String> {
        self.problem.lock().ok().and_then(|p| p.clone())
    }

    pub fn behaviour(&self) -> Option<Behaviour> {
        self.behaviour.lock().ok().and_then(|b| *b)
    }

    fn set_privacy(&self, on: Option<bool>) {
        self.privacy
            .store(on.map_or(0, |o| if o { 2 } else { 1 }), Ordering::Relaxed);
    }

    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            // null until the camera has been asked anything.
            "ok": self.known.load(Ordering::Relaxed).then(|| self.ok.load(Ordering::Relaxed)),
            "privacy": self.privacy(),
            "behaviour": self.behaviour(),
            "problem": self.problem(),
        })
    }
}

/// The controller's side: never blocks.
#[derive(Debug, Clone)]
pub struct BehaviourTx(Arc<watch::Sender<Option<Behaviour>>>);

impl BehaviourTx {
    pub fn send(&self, b: Behaviour) {
        // send_replace also flags a repeat of the same behaviour, which is
        // meant: Attending twice means greet twice.
        self.0.send_replace(Some(b));
    }
}

enum Flow {
    Done,
    Superseded,
}

enum Woke {
    Elapsed,
    Newer,
    Closed,
}

/// What ended a wait while holding a behaviour.
enum Held {
    Behaviour(bool),
    Bearing(bool),
    Nod,
    Sweep,
}

/// What the executor counts.
#[derive(Debug, Default)]
pub struct CameraCounters {
    pub commands: Counter,
    pub failures: Counter,
    /// Moves made to keep the person in view, and sweep steps.
    pub follow_moves: Counter,
    pub sweep_steps: Counter,
}

impl Counted for CameraCounters {
    fn register(&self, r: &mut Registry) {
        register_counters(
            r,
            &[
                (
                    "nuni_camera_commands",
                    "Pan/tilt, preset and privacy commands the camera accepted",
                    &self.commands,
                ),
                (
                    "nuni_camera_failures",
                    "Camera commands that failed (each retried with backoff)",
                    &self.failures,
                ),
                (
                    "nuni_camera_follow_moves",
                    "Pan/tilt moves made to keep the person in view",
                    &self.follow_moves,
                ),
                (
                    "nuni_camera_sweep_steps",
                    "Steps of the sweep across an empty room",
                    &self.sweep_steps,
                ),
            ],
        );
    }
}

struct Exec {
    ptz: Ptz,
    r: Recipes,
    health: Arc<CameraHealth>,
    metrics: Arc<CameraCounters>,
    rx: watch::Receiver<Option<Behaviour>>,
    /// Pan/tilt in degrees from home, by dead reckoning since the last
    /// preset move.
    offset: (f64, f64),
    /// `None` until read from the camera.
    mask: Option<bool>,
    /// At (or turning to) the wall pose: the next non-privacy behaviour
    /// starts by going home.
    away: bool,
    said_no_mask: bool,
    presets: HashMap<String, String>,
    /// When the current outage began, on the clock's monotonic time.
    outage: Option<Duration>,
    clock: SharedClock,
    /// `None` once perception has gone (or there is none).
    bearings: Option<BearingRx>,
    follow: Follow,
    sweep: Sweep,
}

/// What an executor is made of: the camera, what it moves by, where it
/// reports, its clock (pauses, backoff and the capture times of the
/// bearings are on its monotonic time), and the bearings it follows.
#[derive(Debug, Clone)]
pub struct Parts {
    pub ptz: Ptz,
    pub recipes: Recipes,
    pub health: Arc<CameraHealth>,
    pub metrics: Arc<CameraCounters>,
    pub clock: SharedClock,
    pub bearings: Option<BearingRx>,
}

/// An executor's parts and its end of the behaviour slot, kept so that one
/// can be made again: the daemon restarts it in place after a panic (see
/// `supervise::restarting`).
#[derive(Debug, Clone)]
pub struct Executor {
    parts: Parts,
    rx: watch::Receiver<Option<Behaviour>>,
}

/// The sending side, and the executor to run (and run again) behind it:
/// `tokio::spawn(exec.run())`. A run ends when every [`BehaviourTx`] is
/// dropped.
pub fn channel(parts: Parts) -> (BehaviourTx, Executor) {
    let (tx, rx) = watch::channel(None);
    (BehaviourTx(Arc::new(tx)), Executor { parts, rx })
}

impl Executor {
    /// A fresh executor, which starts with the behaviour asked for last
    /// (where the camera is, it does not know: it reads the mask again and
    /// starts its dead reckoning from the next preset move).
    pub fn run(&self) -> impl std::future::Future<Output = ()> + Send + use<> {
        let mut rx = self.rx.clone();
        if rx.borrow().is_some() {
            rx.mark_changed();
        }
        let r = self.parts.recipes.clone();
        Exec {
            follow: Follow::new(r.follow.clone()),
            sweep: Sweep::new(&r.sweep),
            bearings: self.parts.bearings.clone(),
            ptz: self.parts.ptz.clone(),
            r,
            health: self.parts.health.clone(),
            metrics: self.parts.metrics.clone(),
            rx,
            offset: (0.0, 0.0),
            mask: None,
            away: false,
            said_no_mask: false,
            presets: HashMap::new(),
            outage: None,
            clock: self.parts.clock.clone(),
        }
        .run()
    }
}

impl Exec {
    async fn run(mut self) {
        while self.rx.changed().await.is_ok() {
            'latest: loop {
                let Some(b) = *self.rx.borrow_and_update() else {
                    break;
                };
                if let Ok(mut cur) = self.health.behaviour.lock() {
                    *cur = Some(b);
                }
                self.follow.set_behaviour(b);
                let mut failures = 0;
                loop {
                    self.follow.pause(true);
                    let done = self.perform(b).await;
                    self.follow.pause(false);
                    match done {
                        Ok(Flow::Superseded) => continue 'latest,
                        Ok(Flow::Done) => {
                            self.recovered();
                            match self.hold(b).await {
                                Woke::Closed => return,
                                Woke::Newer | Woke::Elapsed => continue 'latest,
                            }
                        }
                        Err(e) => {
                            failures += 1;
                            self.failed(&e);
                            let d = self.r.retry.delay(failures, fastrand::f64());
                            match self.wait(d).await {
                                Woke::Newer => continue 'latest,
                                Woke::Closed => return,
                                Woke::Elapsed => {}
                            }
                        }
                    }
                }
            }
        }
    }

    /// Holds behaviour `b` once its recipe is done, until a newer one
    /// arrives (or the senders are gone): follows the person, nods while
    /// staying, sweeps an empty room. Returns `Elapsed` to have `b`
    /// performed again when the lens mask's state is lost (a refused move):
    /// performing reads it before any motion.
    async fn hold(&mut self, b: Behaviour) -> Woke {
        let mono = self.clock.mono();
        let mut nod_at = (b == Behaviour::Reassurance).then(|| mono + self.r.reassure_every);
        // Without perception nothing could say the room is not empty.
        let sweeping = b == Behaviour::Ambient && self.r.sweep.on && self.bearings.is_some();
        let mut sweep_at = sweeping.then(|| mono + self.r.sweep.after);
        let mut swept = false;
        // Follow and sweep moves that fail back off like a recipe's retries.
        let mut failures = 0;
        let mut quiet_until = Duration::ZERO;
        loop {
            if self.ptz.has_privacy() && self.mask.is_none() {
                return Woke::Elapsed;
            }
            let nod = nod_at.map(|t| self.clock.sleep_until(t));
            let step = sweep_at.map(|t| self.clock.sleep_until(t.max(quiet_until)));
            let bearings = self.bearings.as_mut();
            let woke = tokio::select! {
                // A newer behaviour (privacy above all) before anything else.
                biased;
                r = self.rx.changed() => Held::Behaviour(r.is_ok()),
                () = sleep_opt(nod) => Held::Nod,
                () = sleep_opt(step) => Held::Sweep,
                r = async {
                    match bearings {
                        Some(rx) => rx.changed().await.is_ok(),
                        None => std::future::pending().await,
                    }
                } => Held::Bearing(r),
            };
            let done = match woke {
                Held::Behaviour(open) => {
                    if swept {
                        info!("sweep stopped");
                    }
                    return if open { Woke::Newer } else { Woke::Closed };
                }
                Held::Bearing(false) => {
                    // Perception has gone: nothing to follow, and no way
                    // to know the room is empty.
                    self.bearings = None;
                    sweep_at = None;
                    continue;
                }
                Held::Bearing(true) => {
                    let Some(bearing) = self
                        .bearings
                        .as_mut()
                        .and_then(|rx| *rx.borrow_and_update())
                    else {
                        continue;
                    };
                    if sweeping {
                        // Someone may be in view: the room is not empty, and
                        // the camera holds while perception makes sure.
                        sweep_at = Some(self.clock.mono() + self.r.sweep.after);
                    }
                    if self.clock.mono() < quiet_until {
                        continue;
                    }
                    self.follow_to(&bearing).await
                }
                Held::Nod => {
                    // Slow rhythmic nods for as long as we stay.
                    nod_at = Some(self.clock.mono() + self.r.reassure_every);
                    self.step(Step::Nod).await
                }
                Held::Sweep => {
                    if !swept {
                        swept = true;
                        info!(
                            after_s = self.r.sweep.after.as_secs_f64(),
                            range_deg = self.r.sweep.range_deg,
                            "nobody in view: sweeping the room"
                        );
                    }
                    let (next, done) = self.sweep_step().await;
                    sweep_at = Some(next);
                    done
                }
            };
            match done {
                Ok(()) => {
                    if failures > 0 {
                        self.recovered();
                    }
                    failures = 0;
                }
                Err(e) => {
                    failures += 1;
                    self.failed(&e);
                    quiet_until = self.clock.mono() + self.r.retry.delay(failures, fastrand::f64());
                }
            }
        }
    }

    /// One bearing through the follow controller, and the move it asks for.
    async fn follow_to(&mut self, bearing: &Bearing) -> Result<(), CameraError> {
        let now = self.clock.mono();
        match self.follow.decide(now, bearing, self.offset) {
            Decision::Hold(Hold::Off | Hold::Centred) => Ok(()),
            Decision::Hold(why) => {
                debug!(?why, "follow holds");
                Ok(())
            }
            Decision::Move { pan, tilt } => {
                info!(
                    pan,
                    tilt,
                    x = bearing.x,
                    y = bearing.y,
                    since_capture_ms = now.saturating_sub(bearing.captured).as_millis() as u64,
                    "following the person"
                );
                // Counted as a move even if it fails: it may have started.
                self.follow.followed(now, pan, tilt);
                self.nudge(pan, tilt).await?;
                self.metrics.follow_moves.inc();
                Ok(())
            }
        }
    }

    /// The next step of the sweep: when the one after is due, and how
    /// this one went.
    async fn sweep_step(&mut self) -> (Duration, Result<(), CameraError>) {
        let s = self.r.sweep.clone();
        let local = self.clock.now().with_timezone(&chrono::Local).time();
        if !s.hours.allows(local) {
            let mut done = Ok(());
            if self.offset.0 != 0.0 {
                info!("outside camera.sweep_hours: back home until they begin");
                done = self.step(Step::Home).await;
            }
            return (self.clock.mono() + Duration::from_secs(60), done);
        }
        let (pan, at_end) = self.sweep.next(self.offset.0);
        let mut done = Ok(());
        if pan != 0.0 {
            done = self.nudge(pan, 0.0).await;
            if done.is_ok() {
                self.metrics.sweep_steps.inc();
            }
        }
        // Never sooner than a step's time, so a range too small to move
        // in cannot spin.
        let rest = s.step_every + if at_end { s.pause } else { Duration::ZERO };
        (self.clock.mono() + rest, done)
    }

    fn sleep(&self, d: Duration) -> crate::clock::Sleep {
        self.clock.sleep_until(self.clock.mono().saturating_add(d))
    }

    /// Sleeps `d`, or less if a newer behaviour arrives or the senders
    /// are gone (the daemon is stopping).
    async fn wait(&mut self, d: Duration) -> Woke {
        tokio::select! {
            _ = self.sleep(d) => Woke::Elapsed,
            r = self.rx.changed() => if r.is_ok() { Woke::Newer } else { Woke::Closed },
        }
    }

    async fn perform(&mut self, b: Behaviour) -> Result<Flow, CameraError> {
        crate::fault::panic_once_at("camera-perform");
        let mut steps: Vec<Step> = Vec::new();
        if self.ptz.has_privacy() {
            if self.mask.is_none() {
                let on = self.ptz.privacy().await?;
                self.mask = Some(on);
                self.health.set_privacy(Some(on));
                // A mask we did not expect may come with the app's own
                // privacy position: go home after lifting it.
                self.away |= on;
                if on && b != Behaviour::Privacy {
                    // A mask nuni did not put on (a restart mid-privacy, the
                    // app) would blind the monitor for good; privacy is the
                    // palm gesture's, with its timeout.
                    warn!("the lens mask is on; turning it off so nuni can see");
                }
            }
            if self.mask == Some(true) && b != Behaviour::Privacy {
                steps.push(Step::Mask(false));
            }
        }
        let recipe = recipe(b);
        // Leaving the wall pose always goes home first, even if the last
        // attempt stopped between the mask and the move.
        if b != Behaviour::Privacy && self.away && recipe.first() != Some(&Step::Home) {
            steps.push(Step::Home);
        }
        steps.extend_from_slice(recipe);
        let mut deferred = None;
        for step in steps {
            if self.rx.has_changed().unwrap_or(false) {
                debug!(?b, "behaviour superseded");
                return Ok(Flow::Superseded);
            }
            if step == Step::Pause {
                if let Woke::Newer = self.wait(self.r.pause).await {
                    return Ok(Flow::Superseded);
                }
                continue;
            }
            match self.step(step).await {
                Ok(()) => {}
                // Privacy must not hinge on the wall move: close the lens
                // anyway, then report (and retry) the move.
                Err(e) if step == Step::Wall => deferred = Some(e),
                Err(e) => return Err(e),
            }
        }
        match deferred {
            Some(e) => Err(e),
            None => Ok(Flow::Done),
        }
    }

    async fn step(&mut self, step: Step) -> Result<(), CameraError> {
        let moves = !matches!(step, Step::Mask(_) | Step::Pause);
        if moves && self.mask == Some(true) {
            debug!(?step, "lens mask on: no motor command");
            return Ok(());
        }
        match step {
            Step::Home => {
                let name = self.r.home.clone();
                let turn = if self.away {
                    UNKNOWN_TURN_DEG
                } else {
                    self.offset.0.abs() + self.offset.1.abs()
                };
                self.preset(&name).await?;
                self.follow.moved(self.clock.mono(), turn, 0.0);
                self.offset = (0.0, 0.0);
                self.away = false;
                self.health.set_aim(Some(self.offset));
            }
            Step::Wall => {
                // Counted as away before the move: a half-done turn must
                // also end with a return home.
                self.away = true;
                let name = self.r.wall.clone();
                self.preset(&name).await?;
                self.follow.moved(self.clock.mono(), UNKNOWN_TURN_DEG, 0.0);
                self.offset = (0.0, 0.0);
                self.health.set_aim(None);
            }
            Step::Lean => {
                let d = -self.r.lean - self.offset.1;
                self.nudge(0.0, d).await?;
            }
            Step::Nod => {
                self.nudge(0.0, -self.r.nod).await?;
                // Even if superseded meanwhile, come back up: the next
                // recipe starts from this pose.
                // A plain sleep: a newer behaviour is noticed at the next
                // step boundary, not consumed here.
                self.sleep(self.r.pause / 2).await;
                self.nudge(0.0, self.r.nod).await?;
            }
            Step::DoubleTake => {
                self.nudge(self.r.double_take, 0.0).await?;
                self.sleep(self.r.pause / 2).await;
                self.nudge(-self.r.double_take, 0.0).await?;
            }
            Step::Mask(_) if !self.ptz.has_privacy() => {
                if !self.said_no_mask {
                    self.said_no_mask = true;
                    warn!(
                        "this camera backend has no privacy mode: facing the wall is all nuni can do"
                    );
                }
            }
            Step::Mask(on) if self.mask == Some(on) => {}
            Step::Mask(on) => {
                if let Err(e) = self.ptz.set_privacy(on).await {
                    // It may have been applied before the failure: read it
                    // again before the next motion.
                    self.mask = None;
                    self.health.set_privacy(None);
                    return Err(e);
                }
                self.count();
                self.mask = Some(on);
                self.health.set_privacy(Some(on));
                info!(on, "camera lens mask");
            }
            Step::Pause => {}
        }
        Ok(())
    }

    async fn nudge(&mut self, pan: f64, tilt: f64) -> Result<(), CameraError> {
        if pan == 0.0 && tilt == 0.0 {
            return Ok(());
        }
        // Follow and sweep moves come here directly, not through `step`;
        // a camera with a lens mask moves only while it is known to be off.
        if self.ptz.has_privacy() && self.mask != Some(false) {
            debug!(pan, tilt, "lens mask on or unknown: no motor command");
            return Ok(());
        }
        self.ptz
            .nudge(pan, tilt)
            .await
            .inspect_err(|e| self.refused(e))?;
        self.count();
        self.follow.moved(self.clock.mono(), pan, tilt);
        self.offset = (self.offset.0 + pan, self.offset.1 + tilt);
        if !self.away {
            self.health.set_aim(Some(self.offset));
        }
        Ok(())
    }

    async fn preset(&mut self, name: &str) -> Result<(), CameraError> {
        if !self.presets.contains_key(name) {
            self.presets = self
                .ptz
                .presets()
                .await?
                .into_iter()
                .map(|(id, n)| (n, id))
                .collect();
        }
        let id = self
            .presets
            .get(name)
            .cloned()
            .ok_or_else(|| CameraError::NoPreset(name.to_string()))?;
        match self
            .ptz
            .goto_preset_id(&id)
            .await
            .inspect_err(|e| self.refused(e))
        {
            Err(e @ CameraError::Tapo(super::tapo::TapoError::NoSuchPreset(_))) => {
                // Deleted in the app since we listed them: list again next time.
                self.presets.clear();
                Err(e)
            }
            r => {
                r?;
                self.count();
                Ok(())
            }
        }
    }

    /// A motion refused because of the mask means our idea of the mask is
    /// wrong (set in the app, or a lost reply): read it again.
    fn refused(&mut self, e: &CameraError) {
        if matches!(e, CameraError::Tapo(super::tapo::TapoError::PrivacyOn)) {
            self.mask = None;
        }
    }

    fn count(&self) {
        self.metrics.commands.inc();
    }

    fn failed(&mut self, e: &CameraError) {
        // The problem first, the counter last: whoever sees the count
        // can read why.
        if let Ok(mut p) = self.health.problem.lock() {
            *p = Some(e.to_string());
        }
        self.health.ok.store(false, Ordering::Relaxed);
        self.health.known.store(true, Ordering::Relaxed);
        self.metrics.failures.inc();
        if self.outage.is_none() {
            self.outage = Some(self.clock.mono());
            warn!(error = %e, "camera command failed; retrying with backoff (logged once until it recovers)");
        } else {
            debug!(error = %e, "camera still failing");
        }
    }

    fn recovered(&mut self) {
        self.health.ok.store(true, Ordering::Relaxed);
        self.health.known.store(true, Ordering::Relaxed);
        if let Ok(mut p) = self.health.problem.lock() {
            *p = None;
        }
        if let Some(since) = self.outage.take() {
            info!(
                after_s = self.clock.mono().saturating_sub(since).as_secs_f64(),
                "camera commands work again"
            );
        }
    }
}

async fn sleep_opt(s: Option<crate::clock::Sleep>) {
    match s {
        Some(s) => s.await,
        None => std::future::pending().await,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn privacy_shuts_the_lid_last_and_every_recipe_is_finite() {
        assert_eq!(recipe(Behaviour::Privacy).last(), Some(&Step::Mask(true)));
        assert_eq!(recipe(Behaviour::Privacy).first(), Some(&Step::Wall));
        assert!(recipe(Behaviour::Waiting).is_empty(), "waiting holds still");
        for b in [
            Behaviour::Ambient,
            Behaviour::Attending,
            Behaviour::HesitateThenAsk,
            Behaviour::StandDown,
            Behaviour::Reassurance,
        ] {
            assert!(
                !recipe(b).contains(&Step::Mask(true)),
                "{b:?} must not shut the lens"
            );
        }
        assert_eq!(recipe(Behaviour::StandDown).last(), Some(&Step::Home));
    }
}
