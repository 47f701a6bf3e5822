//! The setup page and its API: what `nuni setup` serves until the person
//! has finished. Every `/api/setup/` request carries the one-time code
//! (`X-Nuni-Setup-Code`); the page itself shows the code only to the
//! device's own display (a request from loopback).

use super::camera::{self, CameraForm, CameraSeen};
use super::code::Code;
use super::contacts::{self, Checked, ContactForm};
use super::drill::{self, Drill};
use super::edit::{self, CameraAnswer};
use super::files::Root;
use super::options::Options;
use crate::camera::discovery;
use axum::Router;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{ConnectInfo, DefaultBodyLimit, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use tokio_util::sync::CancellationToken;

const PAGE: &str = include_str!("page.html");
const CODE_HEADER: &str = "x-nuni-setup-code";
/// Wrong codes before a fresh one is drawn (six digits: a guesser's odds
/// stay one in a hundred thousand per code).
const WRONG_CODES: u32 = 10;
const MAX_BODY: usize = 16 * 1024;

/// What the person did so far.
#[derive(Debug)]
struct Session {
    code: Code,
    wrong: u32,
    camera: Option<(CameraAnswer, [String; 2], CameraSeen)>,
    room: Option<String>,
    contacts: Option<Vec<Checked>>,
    drill: Option<Drill>,
    look: Option<super::look::Look>,
    install: Option<super::needs::Install>,
    done: bool,
}

#[derive(Clone)]
struct Ctx {
    opts: Arc<Options>,
    session: Arc<Mutex<Session>>,
    /// Told when setup is done, so `nuni setup` can end.
    finished: CancellationToken,
    /// A fresh code drawn after too many wrong ones: the terminal says it.
    announce: Arc<dyn Fn(&str) + Send + Sync>,
}

impl Ctx {
    fn session(&self) -> std::sync::MutexGuard<'_, Session> {
        self.session.lock().unwrap_or_else(|p| p.into_inner())
    }
}

fn error(status: StatusCode, field: Option<&str>, message: impl Into<String>) -> Response {
    let body = serde_json::json!({ "error": message.into(), "field": field });
    (
        status,
        [(header::CONTENT_TYPE, "application/json")],
        body.to_string(),
    )
        .into_response()
}

fn json(value: &impl serde::Serialize) -> Response {
    let body = serde_json::to_string(value).unwrap_or_else(|_| "{}".into());
    ([(header::CONTENT_TYPE, "application/json")], body).into_response()
}

/// Refuses a request without the code (or once setup is done).
fn admitted(ctx: &Ctx, headers: &HeaderMap) -> Result<(), Response> {
    let given = headers
        .get(CODE_HEADER)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    let mut s = ctx.session();
    if s.done {
        return Err(error(
            StatusCode::GONE,
            None,
            "setup is done; run `nuni setup` again to change something",
        ));
    }
    if s.code.admits(given) {
        s.wrong = 0;
        return Ok(());
    }
    if !given.is_empty() {
        s.wrong += 1;
        if s.wrong >= WRONG_CODES {
            if let Ok(fresh) = Code::new() {
                s.code = fresh;
                s.wrong = 0;
                (ctx.announce)(s.code.shown());
            }
        }
    }
    Err(error(
        StatusCode::UNAUTHORIZED,
        Some("code"),
        "the one-time code shown on the bedside display (or in the terminal) is needed",
    ))
}

/// An admitted request's JSON body.
fn admitted_body<T: serde::de::DeserializeOwned>(
    ctx: &Ctx,
    headers: &HeaderMap,
    b: Result<Bytes, BytesRejection>,
) -> Result<T, Response> {
    admitted(ctx, headers)?;
    body(b)
}

fn body<T: serde::de::DeserializeOwned>(b: Result<Bytes, BytesRejection>) -> Result<T, Response> {
    let b = b.map_err(|e| error(StatusCode::BAD_REQUEST, None, e.body_text()))?;
    serde_json::from_slice(&b)
        .map_err(|e| error(StatusCode::BAD_REQUEST, None, format!("invalid JSON: {e}")))
}

async fn page(State(ctx): State<Ctx>, ConnectInfo(peer): ConnectInfo<SocketAddr>) -> Response {
    // The display is the device's own screen: it shows the code, and its
    // page sends it; a phone types it.
    let code = if peer.ip().is_loopback() {
        ctx.session().code.shown().to_owned()
    } else {
        String::new()
    };
    let html = PAGE.replace("{{CODE}}", &code);
    ([(header::CONTENT_TYPE, "text/html; charset=utf-8")], html).into_response()
}

/// What is set already (a second run shows it) and what this run did.
async fn state(State(ctx): State<Ctx>, headers: HeaderMap) -> Response {
    if let Err(r) = admitted(&ctx, &headers) {
        return r;
    }
    let root = Root::new(&ctx.opts.root);
    let current = match root.read_config() {
        Ok(Some(t)) => edit::parse(&t)
            .map(|d| edit::current(&d))
            .unwrap_or_default(),
        Ok(None) => edit::Current::default(),
        Err(e) => return error(StatusCode::INTERNAL_SERVER_ERROR, None, e.to_string()),
    };
    let s = ctx.session();
    json(&serde_json::json!({
        "current": current,
        "config": root.config(),
        "camera": s.camera.as_ref().map(|c| (&c.0.host, &c.2)),
        "room": s.room,
    }))
}

async fn cameras(State(ctx): State<Ctx>, headers: HeaderMap) -> Response {
    if let Err(r) = admitted(&ctx, &headers) {
        return r;
    }
    match discovery::discover(ctx.opts.discover).await {
        Ok(found) => json(&serde_json::json!({
            "cameras": found.iter().map(|c| serde_json::json!({
                "host": c.host(), "name": c.name, "model": c.hardware,
            })).collect::<Vec<_>>()
        })),
        Err(e) => error(StatusCode::SERVICE_UNAVAILABLE, None, e.to_string()),
    }
}

async fn set_camera(
    State(ctx): State<Ctx>,
    headers: HeaderMap,
    b: Result<Bytes, BytesRejection>,
) -> Response {
    let form: CameraForm = match admitted_body(&ctx, &headers, b) {
        Ok(f) => f,
        Err(r) => return r,
    };
    match camera::check(&form).await {
        Ok((answer, secrets, seen)) => {
            let r = json(&seen);
            ctx.session().camera = Some((answer, secrets, seen));
            r
        }
        Err(refusal) => error(
            StatusCode::UNPROCESSABLE_ENTITY,
            Some(&refusal.field),
            refusal.words,
        ),
    }
}

#[derive(serde::Deserialize)]
struct RoomForm {
    room: String,
}

async fn set_room(
    State(ctx): State<Ctx>,
    headers: HeaderMap,
    b: Result<Bytes, BytesRejection>,
) -> Response {
    let form: RoomForm = match admitted_body(&ctx, &headers, b) {
        Ok(f) => f,
        Err(r) => return r,
    };
    let room = form.room.trim();
    if room.is_empty() || room.len() > 64 || room.chars().any(char::is_control) {
        return error(
            StatusCode::UNPROCESSABLE_ENTITY,
            Some("room"),
            "the room's name, as the family calls it (at most 64 characters)",
        );
    }
    ctx.session().room = Some(room.to_owned());
    json(&serde_json::json!({ "room": room }))
}

async fn finish(State(ctx): State<Ctx>, headers: HeaderMap) -> Response {
    if let Err(r) = admitted(&ctx, &headers) {
        return r;
    }
    // What this run learned besides the answers typed: the floor, and
    // what the ear heard (both answers turn voice on; with the templates
    // recogniser, their recordings are the person's own).
    struct Learned {
        floor: Option<Vec<crate::perception::down::Footprint>>,
        voice: bool,
        recorded: Option<super::hear::Recorded>,
    }
    let (camera, room, contacts, learned) = {
        let s = ctx.session();
        let look = s.look.as_ref();
        let heard = look.map(|l| l.ear.status()).filter(|h| h.help && h.okay);
        let learned = Learned {
            floor: look.map(|l| l.floor()).filter(|f| !f.is_empty()),
            voice: heard.is_some(),
            recorded: heard
                .filter(|h| h.templates)
                .and(look)
                .map(|l| l.ear.recorded()),
        };
        (
            s.camera.clone(),
            s.room.clone(),
            s.contacts.clone(),
            learned,
        )
    };
    let opts = ctx.opts.clone();
    let done = tokio::task::spawn_blocking(move || {
        let answers = super::write::Answers {
            camera: camera.as_ref().map(|(a, s, _)| (a, s)),
            room: room.as_deref(),
            contacts: contacts.as_deref(),
            floor: learned.floor.as_deref(),
            voice: learned.voice.then_some(true),
            templates: learned.recorded.as_deref(),
        };
        super::write::write(&opts, answers)
    })
    .await;
    match done {
        Ok(Ok(written)) => {
            let mut s = ctx.session();
            s.done = true;
            s.code.spend();
            // The camera's stream is the daemon's now.
            let look = s.look.take();
            drop(s);
            tokio::task::spawn_blocking(move || drop(look));
            ctx.finished.cancel();
            json(&written)
        }
        Ok(Err(e @ super::write::SetupError::NoCamera)) => {
            error(StatusCode::CONFLICT, Some("camera"), e.to_string())
        }
        Ok(Err(e @ super::write::SetupError::NoContacts)) => {
            error(StatusCode::CONFLICT, Some("contacts"), e.to_string())
        }
        Ok(Err(e)) => error(StatusCode::UNPROCESSABLE_ENTITY, None, e.to_string()),
        Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, None, e.to_string()),
    }
}

#[derive(serde::Deserialize)]
struct ContactsForm {
    contacts: Vec<ContactForm>,
}

/// A word nobody can guess, for an ntfy reply topic.
fn random_word() -> String {
    let mut b = [0u8; 6];
    if getrandom::fill(&mut b).is_err() {
        b = fastrand::u64(..).to_le_bytes()[..6]
            .try_into()
            .unwrap_or_default();
    }
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// The people who come, in ladder order: checked one by one, then as the
/// file they go into (as `check-config` checks it).
async fn set_contacts(
    State(ctx): State<Ctx>,
    headers: HeaderMap,
    b: Result<Bytes, BytesRejection>,
) -> Response {
    let form: ContactsForm = match admitted_body(&ctx, &headers, b) {
        Ok(f) => f,
        Err(r) => return r,
    };
    let checked = match contacts::check(&form.contacts, random_word) {
        Ok(c) => c,
        Err(refusal) => {
            return error(
                StatusCode::UNPROCESSABLE_ENTITY,
                Some(&refusal.field),
                refusal.words,
            );
        }
    };
    let answers = super::write::Answers {
        contacts: Some(&checked),
        ..Default::default()
    };
    if let Err(e) = super::write::candidate(&ctx.opts, answers) {
        return error(
            StatusCode::UNPROCESSABLE_ENTITY,
            Some("contacts"),
            e.to_string(),
        );
    }
    let shown: Vec<_> = checked.iter().map(|c| &c.contact).collect();
    let r = json(&serde_json::json!({ "contacts": shown }));
    let mut s = ctx.session();
    s.contacts = Some(checked);
    // A test of the contacts as they were is not a test of these.
    if let Some(d) = s.drill.take() {
        d.stop();
    }
    r
}

/// "Send a test alert": the saved contacts called, in ladder order.
async fn start_drill(State(ctx): State<Ctx>, headers: HeaderMap) -> Response {
    if let Err(r) = admitted(&ctx, &headers) {
        return r;
    }
    let mut s = ctx.session();
    let Some(contacts) = s.contacts.clone() else {
        return error(
            StatusCode::CONFLICT,
            Some("contacts"),
            "save the people who come first",
        );
    };
    if s.drill.as_ref().is_some_and(|d| !d.task.is_finished()) {
        return error(
            StatusCode::CONFLICT,
            Some("drill"),
            "a test alert is still going: wait for it to end",
        );
    }
    let room = s.room.clone().unwrap_or_else(|| "bedroom".into());
    let clock: crate::clock::SharedClock = Arc::new(crate::clock::SystemClock::new());
    match drill::start(
        contacts,
        "nuni".into(),
        room,
        ctx.opts.policy,
        clock,
        ctx.finished.child_token(),
    ) {
        Ok(d) => {
            let view = d.view.lock().unwrap_or_else(|p| p.into_inner()).clone();
            s.drill = Some(d);
            json(&view)
        }
        Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, Some("drill"), e),
    }
}

/// Where the test alert is.
async fn drill_state(State(ctx): State<Ctx>, headers: HeaderMap) -> Response {
    if let Err(r) = admitted(&ctx, &headers) {
        return r;
    }
    let s = ctx.session();
    let Some(d) = &s.drill else {
        return error(
            StatusCode::NOT_FOUND,
            Some("drill"),
            "no test alert was sent",
        );
    };
    let view = d.view.lock().unwrap_or_else(|p| p.into_inner()).clone();
    // Its task is its owner: one that ended without finishing died.
    if d.task.is_finished() && !view.over {
        return error(
            StatusCode::INTERNAL_SERVER_ERROR,
            Some("drill"),
            "the test alert stopped before it was over; send it again",
        );
    }
    json(&view)
}

/// The live picture starts (again) on the camera just connected.
async fn start_look(State(ctx): State<Ctx>, headers: HeaderMap) -> Response {
    if let Err(r) = admitted(&ctx, &headers) {
        return r;
    }
    let Some((answer, secrets, _)) = ctx.session().camera.clone() else {
        return error(
            StatusCode::CONFLICT,
            Some("camera"),
            "connect the camera first",
        );
    };
    let opts = ctx.opts.clone();
    let started = tokio::task::spawn_blocking(move || {
        let answers = super::write::Answers {
            camera: Some((&answer, &secrets)),
            ..Default::default()
        };
        let (_, cfg) = super::write::candidate(&opts, answers).map_err(|e| e.to_string())?;
        super::look::Look::start(cfg, Some(secrets[0].clone()))
    })
    .await;
    let look = match started {
        Ok(Ok(l)) => l,
        Ok(Err(e)) => return error(StatusCode::UNPROCESSABLE_ENTITY, Some("look"), e),
        Err(e) => {
            return error(
                StatusCode::INTERNAL_SERVER_ERROR,
                Some("look"),
                e.to_string(),
            );
        }
    };
    let status = look.status();
    let old = ctx.session().look.replace(look);
    tokio::task::spawn_blocking(move || drop(old));
    json(&status)
}

/// What the picture shows: people, the floor learned, or why nothing.
async fn look_state(State(ctx): State<Ctx>, headers: HeaderMap) -> Response {
    with_look(&ctx, &headers, |l| json(&l.status()))
}

/// `answer` of the open picture, for an admitted request.
fn with_look(
    ctx: &Ctx,
    headers: &HeaderMap,
    answer: impl FnOnce(&super::look::Look) -> Response,
) -> Response {
    if let Err(r) = admitted(ctx, headers) {
        return r;
    }
    match &ctx.session().look {
        Some(l) => answer(l),
        None => error(
            StatusCode::NOT_FOUND,
            Some("look"),
            "the picture is not open",
        ),
    }
}

/// The newest picture, as a JPEG (never cached: it is live).
async fn look_picture(State(ctx): State<Ctx>, headers: HeaderMap) -> Response {
    if let Err(r) = admitted(&ctx, &headers) {
        return r;
    }
    let jpeg = ctx.session().look.as_ref().and_then(|l| l.jpeg());
    match jpeg {
        Some(j) => (
            [
                (header::CONTENT_TYPE, "image/jpeg"),
                (header::CACHE_CONTROL, "no-store"),
            ],
            j.as_ref().clone(),
        )
            .into_response(),
        None => error(
            StatusCode::SERVICE_UNAVAILABLE,
            Some("look"),
            "no picture yet",
        ),
    }
}

#[derive(Default, serde::Deserialize)]
#[serde(default)]
struct HearForm {
    /// With the templates recogniser: which answer is recorded now.
    answer: String,
}

/// "Can you hear me?": the ear listens for a while on the camera's sound.
async fn start_hearing(
    State(ctx): State<Ctx>,
    headers: HeaderMap,
    b: Result<Bytes, BytesRejection>,
) -> Response {
    let form: HearForm = match admitted_body(&ctx, &headers, b) {
        Ok(f) => f,
        Err(r) => return r,
    };
    let s = ctx.session();
    let Some(look) = &s.look else {
        return error(
            StatusCode::CONFLICT,
            Some("look"),
            "show the picture first: the microphone is the camera's",
        );
    };
    look.ear.check(HEAR_S, &form.answer);
    json(&look.ear.status())
}

/// Listen this long for "help" and "I'm okay" (the question included).
const HEAR_S: f64 = 20.0;

/// What the ear heard so far.
async fn hearing(State(ctx): State<Ctx>, headers: HeaderMap) -> Response {
    with_look(&ctx, &headers, |l| json(&l.ear.status()))
}

/// The configuration this run would write (the camera as answered so far).
fn candidate_config(ctx: &Ctx) -> Result<crate::config::Config, Response> {
    let camera = ctx.session().camera.clone();
    let answers = super::write::Answers {
        camera: camera.as_ref().map(|(a, s, _)| (a, s)),
        ..Default::default()
    };
    super::write::candidate(&ctx.opts, answers)
        .map(|(_, cfg)| cfg)
        .map_err(|e| error(StatusCode::UNPROCESSABLE_ENTITY, None, e.to_string()))
}

/// What the daemon needs, each found (and loaded) or not.
async fn needs(State(ctx): State<Ctx>, headers: HeaderMap) -> Response {
    if let Err(r) = admitted(&ctx, &headers) {
        return r;
    }
    let cfg = match candidate_config(&ctx) {
        Ok(c) => c,
        Err(r) => return r,
    };
    match tokio::task::spawn_blocking(move || super::needs::check(&cfg)).await {
        Ok(n) => json(&serde_json::json!({ "needs": n })),
        Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, None, e.to_string()),
    }
}

#[derive(serde::Deserialize)]
struct InstallForm {
    id: String,
}

/// Installs one missing model with the packaged script.
async fn start_install(
    State(ctx): State<Ctx>,
    headers: HeaderMap,
    b: Result<Bytes, BytesRejection>,
) -> Response {
    let form: InstallForm = match admitted_body(&ctx, &headers, b) {
        Ok(f) => f,
        Err(r) => return r,
    };
    let cfg = match candidate_config(&ctx) {
        Ok(c) => c,
        Err(r) => return r,
    };
    // Where it goes, from the configuration alone: checking it would load
    // the runtime and the model for nothing.
    let (Some(dest), Some(args)) = (
        super::needs::path_of(&cfg, &form.id),
        super::needs::prepare_args(&form.id),
    ) else {
        return error(
            StatusCode::UNPROCESSABLE_ENTITY,
            Some("id"),
            "nothing setup can install by that name",
        );
    };
    let mut s = ctx.session();
    if s.install.as_ref().is_some_and(|i| i.progress().running) {
        return error(
            StatusCode::CONFLICT,
            Some("id"),
            "an install is still going: wait for it to end",
        );
    }
    match super::needs::Install::start(&form.id, &ctx.opts.prepare, args, &dest) {
        Ok(i) => {
            let p = i.progress();
            s.install = Some(i);
            json(&p)
        }
        Err(e) => error(StatusCode::UNPROCESSABLE_ENTITY, Some("id"), e),
    }
}

/// How the install goes.
async fn install_state(State(ctx): State<Ctx>, headers: HeaderMap) -> Response {
    if let Err(r) = admitted(&ctx, &headers) {
        return r;
    }
    match &ctx.session().install {
        Some(i) => json(&i.progress()),
        None => error(
            StatusCode::NOT_FOUND,
            Some("id"),
            "nothing is being installed",
        ),
    }
}

async fn not_found() -> Response {
    error(StatusCode::NOT_FOUND, None, "no such page")
}

/// The setup page on `listener` until setup is done (then `finished` is
/// cancelled, and the server ends once its last answer is sent) or
/// `stop`.
pub fn serve(
    listener: tokio::net::TcpListener,
    opts: Options,
    code: Code,
    announce: Arc<dyn Fn(&str) + Send + Sync>,
    stop: CancellationToken,
) -> (CancellationToken, tokio::task::JoinHandle<()>) {
    let finished = CancellationToken::new();
    let ctx = Ctx {
        opts: Arc::new(opts),
        session: Arc::new(Mutex::new(Session {
            code,
            wrong: 0,
            camera: None,
            room: None,
            contacts: None,
            drill: None,
            look: None,
            install: None,
            done: false,
        })),
        finished: finished.clone(),
        announce,
    };
    let app = Router::new()
        .route("/", get(page))
        .route("/api/setup/state", get(state))
        .route("/api/setup/cameras", get(cameras))
        .route("/api/setup/camera", post(set_camera))
        .route("/api/setup/room", post(set_room))
        .route("/api/setup/contacts", post(set_contacts))
        .route("/api/setup/look", post(start_look).get(look_state))
        .route("/api/setup/look.jpg", get(look_picture))
        .route("/api/setup/hear", post(start_hearing).get(hearing))
        .route("/api/setup/needs", get(needs))
        .route("/api/setup/install", post(start_install).get(install_state))
        .route("/api/setup/drill", post(start_drill).get(drill_state))
        .route("/api/setup/finish", post(finish))
        .fallback(not_found)
        .layer(DefaultBodyLimit::max(MAX_BODY))
        .with_state(ctx)
        .into_make_service_with_connect_info::<SocketAddr>();
    let end = finished.clone();
    let task = tokio::spawn(async move {
        let _ = axum::serve(listener, app)
            .with_graceful_shutdown(async move {
                tokio::select! {
                    () = end.cancelled() => {}
                    () = stop.cancelled() => {}
                }
            })
            .await;
    });
    (finished, task)
}
