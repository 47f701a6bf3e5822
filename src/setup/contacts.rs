//! The people who come, as the page asks for them: each person's name, how
//! their phone is reached (an ntfy topic, a Pushover user key, a signed
//! webhook) and how long the ladder waits for them, checked field by field
//! and turned into what the file and the test alert need. Pure.

use super::camera::Refusal;
use super::edit::Contact;
use crate::config::WebhookKind;

/// The ladder's wait for one person, in seconds: long enough to wake and
/// reach a phone, short enough that the next person is not called late.
const WAIT_S: std::ops::RangeInclusive<f64> = 10.0..=3_600.0;
const PUSHOVER_API: &str = "https://api.pushover.net/1/messages.json";
const NTFY_SERVER: &str = "https://ntfy.sh/";

/// One contact as typed.
#[derive(Debug, Clone, Default, serde::Deserialize)]
#[serde(default)]
pub struct ContactForm {
    pub person: String,
    /// "ntfy", "pushover" or "webhook".
    pub channel: String,
    /// ntfy: the topic (a URL, or a bare topic on ntfy.sh); webhook: its
    /// URL; Pushover: empty (Pushover's own API), or another API's URL.
    pub address: String,
    /// Pushover: the user or group key.
    pub key: String,
    /// ntfy: an access token (optional); Pushover: the application's API
    /// token; webhook: its `whsec_` signing secret.
    pub secret: String,
    pub wait_s: Option<f64>,
}

/// A contact checked: as the file has it, and its secret.
#[derive(Debug, Clone)]
pub struct Checked {
    pub contact: Contact,
    pub secret: Option<String>,
}

fn refuse(i: usize, field: &str, words: impl Into<String>) -> Refusal {
    Refusal {
        field: format!("contacts.{i}.{field}"),
        words: words.into(),
    }
}

/// Every contact checked, in ladder order; `reply_word` makes the private
/// part of an ntfy reply topic (random on the device).
pub fn check(
    forms: &[ContactForm],
    mut reply_word: impl FnMut() -> String,
) -> Result<Vec<Checked>, Refusal> {
    if forms.is_empty() {
        return Err(Refusal {
            field: "contacts".into(),
            words: "add at least one person who would come: nuni calls them when nobody answers"
                .into(),
        });
    }
    let mut out: Vec<Checked> = Vec::new();
    for (i, f) in forms.iter().enumerate() {
        let who = match f.person.trim() {
            "" => format!("Person {}", i + 1),
            p => p.to_owned(),
        };
        let refuse = |i, field, words: &str| refuse(i, field, format!("{who}: {words}"));
        let person = f.person.trim();
        if person.is_empty() || person.chars().count() > 64 || person.chars().any(char::is_control)
        {
            return Err(refuse(
                i,
                "person",
                "their name, as the person in bed would hear it (\"Maria is on the way.\"), at most 64 characters",
            ));
        }
        let wait_s = f.wait_s.unwrap_or(120.0);
        if !WAIT_S.contains(&wait_s) {
            return Err(refuse(
                i,
                "wait_s",
                "how long to wait for them before calling the next person: 10 to 3600 seconds",
            ));
        }
        let name = unique(word(person, i), &out);
        let secret = Some(f.secret.trim().to_owned()).filter(|s| !s.is_empty());
        let file = secret.as_ref().map(|_| format!("webhook-{name}"));
        let (kind, url, reply_url, user) = match f.channel.as_str() {
            "ntfy" => {
                let url = ntfy_topic(f.address.trim()).ok_or_else(|| {
                    refuse(i, "address", "the ntfy topic their phone follows: a word like maria-nuni-7f3k (on ntfy.sh), or its URL (https://ntfy.example.org/maria-nuni-7f3k)")
                })?;
                let reply = reply_topic(&url, &reply_word());
                (WebhookKind::Ntfy, url.to_string(), reply, String::new())
            }
            "pushover" => {
                let key = f.key.trim();
                if !pushover_key(key) {
                    return Err(refuse(
                        i,
                        "key",
                        "the Pushover user or group key: 30 letters and digits, shown at the top of pushover.net once logged in",
                    ));
                }
                if !secret.as_deref().is_some_and(pushover_key) {
                    return Err(refuse(
                        i,
                        "secret",
                        "the API token of a Pushover application (pushover.net → Your Applications): 30 letters and digits",
                    ));
                }
                let url = match f.address.trim() {
                    "" => PUSHOVER_API.to_owned(),
                    a => http_url(a)
                        .ok_or_else(|| {
                            refuse(
                                i,
                                "address",
                                "Pushover's API URL (leave it empty for Pushover's own)",
                            )
                        })?
                        .to_string(),
                };
                (WebhookKind::Pushover, url, String::new(), key.to_owned())
            }
            "webhook" => {
                let url = http_url(f.address.trim())
                    .ok_or_else(|| refuse(i, "address", "the receiver's URL (https://...)"))?;
                if let Err(e) =
                    crate::alert::sign::WebhookKey::parse(secret.as_deref().unwrap_or(""))
                {
                    return Err(refuse(
                        i,
                        "secret",
                        &format!("the receiver's signing secret (whsec_...): {e}"),
                    ));
                }
                (
                    WebhookKind::Standard,
                    url.to_string(),
                    String::new(),
                    String::new(),
                )
            }
            _ => {
                return Err(refuse(
                    i,
                    "channel",
                    "how their phone is reached: ntfy, Pushover or a webhook",
                ));
            }
        };
        out.push(Checked {
            contact: Contact {
                name,
                person: person.to_owned(),
                kind,
                url,
                reply_url,
                user,
                secret: file,
                wait_s,
            },
            secret,
        });
    }
    Ok(out)
}

/// A plain word for the webhook's name (and its secret's file): the
/// person's ASCII letters and digits, lower case.
fn word(person: &str, i: usize) -> String {
    let mut w = String::new();
    for c in person.chars() {
        if c.is_ascii_alphanumeric() {
            w.push(c.to_ascii_lowercase());
        } else if !w.is_empty() && !w.ends_with('-') {
            w.push('-');
        }
    }
    let w = w.trim_end_matches('-');
    if w.is_empty() {
        format!("contact-{}", i + 1)
    } else {
        w.chars().take(32).collect()
    }
}

fn unique(name: String, taken: &[Checked]) -> String {
    let free = |n: &str| !taken.iter().any(|c| c.contact.name == n);
    if free(&name) {
        return name;
    }
    (2..)
        .map(|k| format!("{name}-{k}"))
        .find(|n| free(n))
        .unwrap_or(name)
}

fn http_url(s: &str) -> Option<reqwest::Url> {
    reqwest::Url::parse(s)
        .ok()
        .filter(|u| matches!(u.scheme(), "http" | "https") && u.host_str().is_some())
}

/// ntfy topics are 1 to 64 of letters, digits, `-` and `_`.
fn topic_word(t: &str) -> bool {
    (1..=64).contains(&t.len())
        && t.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

fn ntfy_topic(s: &str) -> Option<reqwest::Url> {
    if topic_word(s) {
        return reqwest::Url::parse(NTFY_SERVER).ok()?.join(s).ok();
    }
    let url = http_url(s)?;
    let last = url.path_segments()?.rfind(|p| !p.is_empty())?;
    topic_word(last).then_some(url)
}

/// The reply topic beside a contact's topic, on the same server: its
/// name carries a random word, so a stranger cannot guess where to post
/// (and the button's token is refused anyway, unless it is this device's).
fn reply_topic(topic: &reqwest::Url, word: &str) -> String {
    let mut url = topic.clone();
    let last = url
        .path_segments()
        .and_then(|mut s| s.rfind(|p| !p.is_empty()))
        .unwrap_or("nuni")
        .to_owned();
    let reply: String = format!("{last}-acks-{word}").chars().take(64).collect();
    if let Ok(mut p) = url.path_segments_mut() {
        p.pop_if_empty().pop().push(&reply);
    }
    url.set_query(None);
    url.to_string()
}

fn pushover_key(k: &str) -> bool {
    k.len() == 30 && k.chars().all(|c| c.is_ascii_alphanumeric())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn form(person: &str, channel: &str, address: &str) -> ContactForm {
        ContactForm {
            person: person.into(),
            channel: channel.into(),
            address: address.into(),
            ..ContactForm::default()
        }
    }

    fn word7() -> String {
        "7f3k2q".into()
    }

    #[test]
    fn contacts_become_webhooks_with_their_own_reply_topics() {
        let mut pushover = form("Tom Baker", "pushover", "");
        pushover.key = "gznej3rKEVAvPUxu9vvNnqpmZpokzF".into();
        pushover.secret = " azGDORePK8gMaC0QOYAMyEEuzJnyUi ".into();
        pushover.wait_s = Some(300.0);
        let mut hook = form("Zoë", "webhook", "https://care.example/hooks/nuni");
        hook.secret = "whsec_MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw".into();
        let got = check(
            &[
                form("Maria", "ntfy", "maria-nuni"),
                pushover,
                hook,
                form("Maria", "ntfy", "http://127.0.0.1:8090/sub/maria-2"),
            ],
            word7,
        )
        .unwrap();
        let c: Vec<_> = got.iter().map(|c| &c.contact).collect();
        assert_eq!(c[0].name, "maria");
        assert_eq!(c[0].url, "https://ntfy.sh/maria-nuni");
        assert_eq!(c[0].reply_url, "https://ntfy.sh/maria-nuni-acks-7f3k2q");
        assert_eq!((c[0].secret.as_ref(), c[0].wait_s), (None, 120.0));
        assert_eq!(c[1].name, "tom-baker");
        assert_eq!(c[1].url, PUSHOVER_API);
        assert_eq!(c[1].user, "gznej3rKEVAvPUxu9vvNnqpmZpokzF");
        assert_eq!(c[1].secret.as_deref(), Some("webhook-tom-baker"));
        assert_eq!(
            got[1].secret.as_deref(),
            Some("azGDORePK8gMaC0QOYAMyEEuzJnyUi")
        );
        assert_eq!(c[1].wait_s, 300.0);
        assert_eq!(
            (c[2].name.as_str(), c[2].kind),
            ("zo", WebhookKind::Standard)
        );
        // The same name twice is two webhooks; a topic under a path keeps it.
        assert_eq!(c[3].name, "maria-2");
        assert_eq!(
            c[3].reply_url,
            "http://127.0.0.1:8090/sub/maria-2-acks-7f3k2q"
        );
    }

    #[test]
    fn each_wrong_field_is_named_in_words() {
        let refused = |f: ContactForm| check(&[form("Ann", "ntfy", "ann"), f], word7).unwrap_err();
        assert_eq!(refused(form(" ", "ntfy", "x")).field, "contacts.1.person");
        assert_eq!(refused(form("Ben", "fax", "x")).field, "contacts.1.channel");
        let r = refused(form("Ben", "ntfy", "not a topic!"));
        assert_eq!(r.field, "contacts.1.address");
        assert!(r.words.contains("ntfy topic"), "{}", r.words);
        let mut short = form("Ben", "pushover", "");
        short.key = "abc".into();
        assert_eq!(refused(short.clone()).field, "contacts.1.key");
        short.key = "gznej3rKEVAvPUxu9vvNnqpmZpokzF".into();
        assert_eq!(refused(short).field, "contacts.1.secret");
        let mut hook = form("Ben", "webhook", "https://h.example/x");
        hook.secret = "hunter2".into();
        let r = refused(hook);
        assert_eq!(r.field, "contacts.1.secret");
        assert!(r.words.contains("whsec_"), "{}", r.words);
        let mut slow = form("Ben", "ntfy", "ben");
        slow.wait_s = Some(5.0);
        assert_eq!(refused(slow).field, "contacts.1.wait_s");
        assert_eq!(check(&[], word7).unwrap_err().field, "contacts");
    }
}
