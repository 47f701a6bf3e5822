//! Pushover's receipts: asked about for who acknowledged an emergency
//! message, and cancelled (by receipt and by tag) once the episode is
//! handled. Each call runs in a task of the climber's, all requests of one
//! call at once.

use super::outbox::Outbox;
use super::target::Target;
use crate::store::offload;
use tracing::warn;

/// Asks Pushover about every receipt of the ladders calling, all at once:
/// the acknowledged ones, as (the alert, by, via, the acknowledgement's
/// id).
pub(super) async fn poll(
    ob: Outbox,
    pushover: Vec<(Target, String)>,
    client: reqwest::Client,
) -> Vec<(String, String, String, String)> {
    let receipts = match offload(move || ob.receipts()).await {
        Ok(r) => r,
        Err(e) => {
            warn!(error = %e, "cannot read the Pushover receipts");
            return Vec::new();
        }
    };
    let asks = receipts.into_iter().filter_map(|(alert, target, receipt)| {
        let (t, person) = pushover.iter().find(|(t, _)| t.name == target)?;
        let (client, person, t) = (client.clone(), person.clone(), t.clone());
        Some(async move {
            acknowledged(&client, &t, &receipt).await.then(|| {
                (
                    alert,
                    person,
                    format!("{target} (pushover)"),
                    format!("pushover:{receipt}"),
                )
            })
        })
    });
    futures_util::future::join_all(asks)
        .await
        .into_iter()
        .flatten()
        .collect()
}

/// Whether Pushover says `receipt`'s emergency message was acknowledged
/// (false when it cannot be asked: asked again at the next poll).
pub(crate) async fn acknowledged(client: &reqwest::Client, t: &Target, receipt: &str) -> bool {
    let Ok(mut url) = t.url.join(&format!("receipts/{receipt}.json")) else {
        return false;
    };
    let token = t.token.as_ref().map(|s| s.expose()).unwrap_or_default();
    url.query_pairs_mut().append_pair("token", token);
    let v: serde_json::Value = match client.get(url).send().await {
        Ok(r) if r.status().is_success() => {
            serde_json::from_str(&r.text().await.unwrap_or_default()).unwrap_or_default()
        }
        Ok(r) => {
            warn!(target = %t.name, status = r.status().as_u16(), "Pushover refused a receipt query");
            return false;
        }
        Err(e) => {
            warn!(target = %t.name, error = %e.without_url(), "cannot ask Pushover about a receipt");
            return false;
        }
    };
    v["acknowledged"].as_i64() == Some(1)
}

/// Cancels every Pushover message of an alert's episode, by receipt and by
/// tag (each message is tagged with its id, so one whose answer was lost,
/// and whose receipt nuni never learned, is cancelled too), all at once.
pub(super) async fn cancel(
    ob: Outbox,
    alert_id: String,
    pushover: Vec<(Target, String)>,
    client: reqwest::Client,
) {
    let Ok(all) = offload(move || ob.to_cancel(&alert_id)).await else {
        return;
    };
    let mut urls = Vec::new();
    for (target, receipt, message) in all {
        let Some((t, _)) = pushover.iter().find(|(t, _)| t.name == target) else {
            continue;
        };
        let token = t
            .token
            .as_ref()
            .map(|s| s.expose().to_owned())
            .unwrap_or_default();
        let by_tag = t
            .url
            .join(&format!("receipts/cancel_by_tag/{message}.json"));
        let by_receipt =
            receipt.and_then(|r| t.url.join(&format!("receipts/{r}/cancel.json")).ok());
        for url in by_receipt.into_iter().chain(by_tag.ok()) {
            if !urls.iter().any(|(u, _, _)| *u == url) {
                urls.push((url, token.clone(), target.clone()));
            }
        }
    }
    let sends = urls.into_iter().map(|(url, token, target)| {
        let body = serde_json::json!({ "token": token }).to_string();
        let req = client.post(url).header("content-type", "application/json").body(body);
        async move {
            if let Err(e) = req.send().await {
                warn!(target = %target, error = %e.without_url(), "cannot cancel a Pushover emergency message; it stops at its expiry");
            }
        }
    });
    futures_util::future::join_all(sends).await;
}
