//! The configuration file, changed one part at a time: what `nuni setup`
//! writes into `/etc/nuni/config.toml`. Edited as a TOML document
//! (`toml_edit`), never re-serialised from the typed config, so the
//! shipped comments and the user's own edits outside the part changed are
//! kept byte for byte. Pure: text in, text out.

use crate::config::WebhookKind;
use toml_edit::{Array, ArrayOfTables, DocumentMut, InlineTable, Item, Table, value};

#[derive(Debug, thiserror::Error)]
pub enum EditError {
    #[error("the configuration is not TOML: {0}")]
    Parse(String),
    #[error("[{0}] is not a table in the configuration")]
    NotATable(String),
}

/// The systemd credential a secret file in `/etc/nuni/credentials/NAME`
/// becomes (the unit's `LoadCredential=nuni:/etc/nuni/credentials`).
pub fn credential(file: &str) -> String {
    format!("nuni_{file}")
}

/// Where the camera's secrets are kept, under `/etc/nuni/credentials/`.
pub const RTSP_PASSWORD: &str = "rtsp-password";
pub const CAMERA_PASSWORD: &str = "camera-password";

/// What the camera step decided.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CameraAnswer {
    pub host: String,
    /// The camera account (Tapo app → camera → Advanced Settings → Camera
    /// Account): the RTSP stream's user, and ONVIF's.
    pub user: String,
    /// Turned through the Tapo local API (the owner's `admin` login, with
    /// privacy mode), or through ONVIF with the camera account.
    pub control: Control,
    /// The control port (0: the backend's own, Tapo 443, ONVIF 2020).
    pub control_port: u16,
    /// The RTSP port and path of the substream.
    pub rtsp_port: u16,
    pub stream: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Control {
    Tapo,
    Onvif,
}

/// The document, or why it is not one.
pub fn parse(text: &str) -> Result<DocumentMut, EditError> {
    text.parse::<DocumentMut>()
        .map_err(|e| EditError::Parse(e.to_string()))
}

fn table<'a>(doc: &'a mut DocumentMut, name: &str) -> Result<&'a mut Table, EditError> {
    let item = doc
        .as_table_mut()
        .entry(name)
        .or_insert_with(|| Item::Table(Table::new()));
    item.as_table_mut()
        .ok_or_else(|| EditError::NotATable(name.to_owned()))
}

fn credential_source(file: &str) -> Item {
    let mut t = InlineTable::new();
    t.insert("credential", credential(file).into());
    value(t)
}

/// Sets `key` in `t`, keeping the comment above it when it was there.
fn set(t: &mut Table, key: &str, v: Item) {
    match t.get_mut(key) {
        Some(old) => {
            // An existing value keeps its place and its comments.
            if let (Some(old_v), Item::Value(mut new_v)) = (old.as_value_mut(), v.clone()) {
                *new_v.decor_mut() = old_v.decor().clone();
                *old_v = new_v;
            } else {
                *old = v;
            }
        }
        None => {
            t.insert(key, v);
        }
    }
}

/// `[source]` reads the camera's substream as the camera account, and
/// `[camera]` turns it as `a.control` says; the passwords come from the
/// credentials `RTSP_PASSWORD` and `CAMERA_PASSWORD`.
pub fn set_camera(doc: &mut DocumentMut, a: &CameraAnswer) -> Result<(), EditError> {
    let source = table(doc, "source")?;
    set(source, "url", value(rtsp_url(a)));
    set(source, "password", credential_source(RTSP_PASSWORD));
    let camera = table(doc, "camera")?;
    let (backend, username) = match a.control {
        Control::Tapo => ("tapo", "admin".to_owned()),
        Control::Onvif => ("onvif", a.user.clone()),
    };
    set(camera, "backend", value(backend));
    set(camera, "host", value(a.host.clone()));
    set(camera, "port", value(i64::from(a.control_port)));
    set(camera, "username", value(username));
    set(camera, "password", credential_source(CAMERA_PASSWORD));
    Ok(())
}

/// The substream's URL, the camera account's user in it (never a
/// password: that is a secret source).
pub fn rtsp_url(a: &CameraAnswer) -> String {
    let host = if a.host.contains(':') {
        format!("[{}]", a.host)
    } else {
        a.host.clone()
    };
    let user = percent_encoding::utf8_percent_encode(&a.user, USERINFO).to_string();
    format!("rtsp://{user}@{host}:{}/{}", a.rtsp_port, a.stream)
}

/// Characters a URL's user part cannot hold as they are.
const USERINFO: &percent_encoding::AsciiSet = &percent_encoding::NON_ALPHANUMERIC
    .remove(b'-')
    .remove(b'.')
    .remove(b'_')
    .remove(b'~');

/// `[daemon] room`: the room's name, in every alert and in Home Assistant.
pub fn set_room(doc: &mut DocumentMut, room: &str) -> Result<(), EditError> {
    set(table(doc, "daemon")?, "room", value(room));
    Ok(())
}

/// One person who comes, as the file has them: an `[[alerts.webhook]]`
/// and a ladder step of its own, in the order they are called.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Contact {
    /// The webhook's name (a plain word made from the person's).
    pub name: String,
    pub person: String,
    pub kind: WebhookKind,
    pub url: String,
    /// ntfy: where the "I'm on my way" button publishes.
    pub reply_url: String,
    /// Pushover: the user or group key.
    pub user: String,
    /// The credentials file holding its secret, if it has one.
    pub secret: Option<String>,
    /// How long the ladder waits for them before calling the next.
    pub wait_s: f64,
}

/// `[[alerts.webhook]]` and `[[alerts.ladder]]` replaced by `contacts`,
/// one step each, in order; the rest of `[alerts]` kept.
pub fn set_contacts(doc: &mut DocumentMut, contacts: &[Contact]) -> Result<(), EditError> {
    let alerts = table(doc, "alerts")?;
    // Right after `[alerts]`'s own keys (a table without a position would
    // go to the end of the file, under another section's comments).
    let at = alerts.position();
    let mut hooks = ArrayOfTables::new();
    let mut ladder = ArrayOfTables::new();
    for c in contacts {
        let mut t = Table::new();
        t.set_position(at);
        t.insert("name", value(&c.name));
        let kind = match c.kind {
            WebhookKind::Standard => "standard",
            WebhookKind::Ntfy => "ntfy",
            WebhookKind::Pushover => "pushover",
        };
        t.insert("kind", value(kind));
        t.insert("url", value(&c.url));
        if let Some(file) = &c.secret {
            t.insert("secret", credential_source(file));
        }
        t.insert("person", value(&c.person));
        if !c.reply_url.is_empty() {
            t.insert("reply_url", value(&c.reply_url));
        }
        if !c.user.is_empty() {
            t.insert("user", value(&c.user));
        }
        hooks.push(t);
        let mut step = Table::new();
        step.set_position(at);
        step.insert("targets", value(Array::from_iter([c.name.as_str()])));
        step.insert("ack_within_s", value(c.wait_s));
        ladder.push(step);
    }
    alerts.insert("webhook", Item::ArrayOfTables(hooks));
    alerts.insert("ladder", Item::ArrayOfTables(ladder));
    Ok(())
}

/// `[voice] enabled`: answers heard in the answer windows.
pub fn set_voice(doc: &mut DocumentMut, enabled: bool) -> Result<(), EditError> {
    set(table(doc, "voice")?, "enabled", value(enabled));
    Ok(())
}

/// What is set already, for a second run to show.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct Current {
    pub camera_host: Option<String>,
    pub camera_backend: Option<String>,
    pub stream: Option<String>,
    pub room: Option<String>,
    pub contacts: usize,
}

pub fn current(doc: &DocumentMut) -> Current {
    let s = |t: &str, k: &str| {
        doc.get(t)
            .and_then(|t| t.get(k))
            .and_then(|v| v.as_str())
            .filter(|v| !v.is_empty())
            .map(str::to_owned)
    };
    Current {
        camera_host: s("camera", "host"),
        camera_backend: s("camera", "backend").filter(|b| b != "none"),
        stream: s("source", "url").map(|u| crate::source::url::redact(&u)),
        room: s("daemon", "room"),
        contacts: doc
            .get("alerts")
            .and_then(|a| a.get("webhook"))
            .and_then(|w| w.as_array_of_tables())
            .map_or(0, |w| w.len()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::config::secret::SecretSource;
    use std::path::Path;

    const SHIPPED: &str = include_str!("../../config.toml");

    fn camera(control: Control) -> CameraAnswer {
        CameraAnswer {
            host: "192.168.1.20".into(),
            user: "cam user".into(),
            control,
            control_port: 0,
            rtsp_port: 554,
            stream: "stream2".into(),
        }
    }

    #[test]
    fn the_camera_is_written_into_the_shipped_file_and_its_comments_kept() {
        let mut doc = parse(SHIPPED).unwrap();
        set_camera(&mut doc, &camera(Control::Tapo)).unwrap();
        set_room(&mut doc, "Mum's room").unwrap();
        let text = doc.to_string();
        let cfg = Config::parse(Path::new("config.toml"), &text).unwrap();
        assert_eq!(cfg.source.url, "rtsp://cam%20user@192.168.1.20:554/stream2");
        assert_eq!(
            cfg.source.password,
            Some(SecretSource::Credential("nuni_rtsp-password".into()))
        );
        assert_eq!(cfg.camera.host.as_deref(), Some("192.168.1.20"));
        assert_eq!(cfg.camera.username.as_deref(), Some("admin"));
        assert_eq!(
            cfg.camera.password,
            Some(SecretSource::Credential("nuni_camera-password".into()))
        );
        assert_eq!(cfg.daemon.room, "Mum's room");
        // Every comment of the shipped file is still there, in order.
        let comments = |t: &str| -> Vec<String> {
            t.lines()
                .filter(|l| l.trim_start().starts_with('#'))
                .map(String::from)
                .collect()
        };
        assert_eq!(comments(&text), comments(SHIPPED));
        // Only the lines of what changed differ.
        let changed: Vec<_> = text
            .lines()
            .filter(|l| !SHIPPED.lines().any(|s| s == *l))
            .collect();
        assert_eq!(changed.len(), 7, "{changed:#?}");
    }

    #[test]
    fn a_second_run_changes_one_part_and_keeps_the_users_own_edits() {
        let mut doc = parse(SHIPPED).unwrap();
        set_camera(&mut doc, &camera(Control::Tapo)).unwrap();
        // The user's own edits, comment and all.
        let edited = doc
            .to_string()
            .replace("ask_s = 2.5", "# slower for Mum\nask_s = 3.5")
            .replace("room = \"bedroom\"", "room = \"upstairs\" # the big one");
        let mut doc = parse(&edited).unwrap();
        assert_eq!(current(&doc).room.as_deref(), Some("upstairs"));
        set_camera(
            &mut doc,
            &CameraAnswer {
                host: "10.0.0.7".into(),
                ..camera(Control::Onvif)
            },
        )
        .unwrap();
        let text = doc.to_string();
        assert!(text.contains("# slower for Mum\nask_s = 3.5"), "{text}");
        assert!(text.contains("room = \"upstairs\" # the big one"));
        let cfg = Config::parse(Path::new("config.toml"), &text).unwrap();
        assert_eq!(cfg.camera.host.as_deref(), Some("10.0.0.7"));
        assert_eq!(cfg.camera.username.as_deref(), Some("cam user"));
        assert_eq!(cfg.source.url, "rtsp://cam%20user@10.0.0.7:554/stream2");
        let now = current(&doc);
        assert_eq!(now.camera_host.as_deref(), Some("10.0.0.7"));
        assert_eq!(now.camera_backend.as_deref(), Some("onvif"));
        assert_eq!(now.contacts, 0);
        assert_eq!(
            now.stream.as_deref(),
            Some("rtsp://cam%20user@10.0.0.7:554/stream2")
        );
    }

    fn contact(name: &str, kind: WebhookKind, wait_s: f64) -> Contact {
        Contact {
            name: name.into(),
            person: name.to_uppercase(),
            kind,
            url: format!("https://ntfy.sh/{name}"),
            reply_url: if kind == WebhookKind::Ntfy {
                format!("https://ntfy.sh/{name}-acks")
            } else {
                String::new()
            },
            user: String::new(),
            secret: (kind == WebhookKind::Standard).then(|| format!("webhook-{name}")),
            wait_s,
        }
    }

    #[test]
    fn contacts_replace_the_webhooks_and_the_ladder_under_alerts() {
        let mut doc = parse(SHIPPED).unwrap();
        let two = [
            contact("anna", WebhookKind::Ntfy, 60.0),
            contact("desk", WebhookKind::Standard, 120.0),
        ];
        set_contacts(&mut doc, &two).unwrap();
        let text = doc.to_string();
        let cfg = Config::parse(Path::new("config.toml"), &text).unwrap();
        let hooks = &cfg.alerts.webhook;
        assert_eq!(hooks.len(), 2);
        assert_eq!(
            (hooks[0].person(), hooks[0].kind),
            ("ANNA", WebhookKind::Ntfy)
        );
        assert_eq!(hooks[0].reply_url, "https://ntfy.sh/anna-acks");
        assert_eq!(
            hooks[1].secret,
            Some(SecretSource::Credential("nuni_webhook-desk".into()))
        );
        let steps: Vec<_> = cfg
            .alerts
            .ladder
            .iter()
            .map(|s| (s.targets.clone(), s.ack_within_s))
            .collect();
        assert_eq!(
            steps,
            [
                (vec!["anna".to_owned()], 60.0),
                (vec!["desk".to_owned()], 120.0)
            ]
        );
        // Under [alerts], before the next section, the comments kept.
        let at = |t: &str| text.find(t).unwrap();
        assert!(at("[alerts]") < at("[[alerts.webhook]]"));
        assert!(at("[[alerts.ladder]]") < at("[mqtt]"), "{text}");
        assert_eq!(
            text.lines().filter(|l| l.starts_with('#')).count(),
            SHIPPED.lines().filter(|l| l.starts_with('#')).count()
        );
        // Saved again, they replace what was there.
        set_contacts(&mut doc, &two[..1]).unwrap();
        let cfg = Config::parse(Path::new("config.toml"), &doc.to_string()).unwrap();
        assert_eq!(cfg.alerts.webhook.len(), 1);
        assert_eq!(cfg.alerts.ladder.len(), 1);
        assert_eq!(current(&doc).contacts, 1);
    }

    #[test]
    fn an_empty_file_gets_the_tables_and_a_broken_one_is_refused() {
        let mut doc = parse("").unwrap();
        set_camera(&mut doc, &camera(Control::Onvif)).unwrap();
        let cfg = Config::parse(Path::new("c.toml"), &doc.to_string()).unwrap();
        assert_eq!(cfg.camera.host.as_deref(), Some("192.168.1.20"));
        assert!(matches!(parse("[camera\nhost ="), Err(EditError::Parse(_))));
        let mut doc = parse("camera = 3").unwrap();
        assert!(matches!(
            set_camera(&mut doc, &camera(Control::Tapo)),
            Err(EditError::NotATable(t)) if t == "source" || t == "camera"
        ));
    }
}
