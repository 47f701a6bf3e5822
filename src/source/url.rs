//! Stream URLs with their secrets kept out of sight: the password comes
//! from a secret source, is put into the URL only when connecting, and
//! every URL that reaches a log line or an error is redacted.

/// Inserts `password` into `url` (replacing any written there).
pub fn with_password(url: &str, password: Option<&str>) -> Result<String, String> {
    let Some(pw) = password else {
        return Ok(url.to_owned());
    };
    let mut u = reqwest::Url::parse(url).map_err(|e| format!("not a URL: {e}"))?;
    if u.username().is_empty() {
        return Err(
            "a password is configured but the URL names no user (rtsp://USER@host/...)".into(),
        );
    }
    u.set_password(Some(pw))
        .map_err(|()| "this URL cannot carry a password".to_owned())?;
    Ok(u.to_string())
}

/// The URL with any password replaced by `***`; non-URLs (file paths)
/// come back unchanged.
pub fn redact(url: &str) -> String {
    match reqwest::Url::parse(url) {
        Ok(mut u) if u.password().is_some() => {
            let _ = u.set_password(Some("***"));
            u.to_string()
        }
        _ => url.to_owned(),
    }
}

/// Whether this names a local file (paced reading, end of file is final).
pub fn is_file(url: &str) -> bool {
    !url.contains("://") || url.starts_with("file:")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn passwords_go_in_only_when_connecting_and_never_into_logs() {
        let u = with_password("rtsp://admin@192.0.2.5:554/stream2", Some("p@ss word")).unwrap();
        assert_eq!(u, "rtsp://admin:p%40ss%20word@192.0.2.5:554/stream2");
        assert_eq!(redact(&u), "rtsp://admin:***@192.0.2.5:554/stream2");
        assert_eq!(redact("rtsp://cam/stream2"), "rtsp://cam/stream2");
        assert_eq!(redact("/var/video/clip.mp4"), "/var/video/clip.mp4");
        assert!(
            with_password("rtsp://cam/stream2", Some("x"))
                .unwrap_err()
                .contains("names no user")
        );
        assert_eq!(with_password("rtsp://cam/s", None).unwrap(), "rtsp://cam/s");
        assert!(is_file("/tmp/a.mp4") && is_file("file:/tmp/a.mp4") && !is_file("rtsp://cam/s"));
    }
}
