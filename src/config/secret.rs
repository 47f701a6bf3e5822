//! Secrets (camera password, webhook secrets, API token). The config file
//! names where a secret lives, not what it is, so the file can be world-
//! readable, checked into a fleet repository, and pasted into a bug report.
//! A resolved [`Secret`] never prints its contents.

use serde::Deserialize;
use std::fmt;
use std::path::{Path, PathBuf};

/// Where a secret comes from. In TOML: `{ file = "/etc/nuni/token" }`,
/// `{ env = "NUNI_API_TOKEN" }`, `{ credential = "api-token" }` (systemd
/// `LoadCredential=`), or, for a bench setup only, `{ value = "..." }`.
#[derive(Clone, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum SecretSource {
    File(PathBuf),
    Env(String),
    Credential(String),
    Value(String),
}

impl fmt::Debug for SecretSource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.describe())
    }
}

/// Serialised as where it comes from, so dumping a config never leaks one.
impl serde::Serialize for SecretSource {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.describe())
    }
}

impl SecretSource {
    /// Where it comes from, never what it is.
    pub fn describe(&self) -> String {
        match self {
            SecretSource::File(p) => format!("file {}", p.display()),
            SecretSource::Env(v) => format!("environment variable {v}"),
            SecretSource::Credential(c) => format!("systemd credential {c}"),
            SecretSource::Value(_) => "inline value".to_owned(),
        }
    }

    /// Reads the secret. `credentials_dir` is `$CREDENTIALS_DIRECTORY`,
    /// passed in so that tests need not touch the process environment.
    pub fn resolve(&self, credentials_dir: Option<&Path>) -> Result<Secret, SecretError> {
        let raw = match self {
            SecretSource::Value(v) => v.clone(),
            SecretSource::Env(name) => std::env::var(name).map_err(|e| match e {
                std::env::VarError::NotPresent => SecretError::EnvUnset(name.clone()),
                std::env::VarError::NotUnicode(_) => SecretError::EnvNotUnicode(name.clone()),
            })?,
            SecretSource::File(path) => read(path)?,
            SecretSource::Credential(name) => {
                let dir = credentials_dir
                    .ok_or_else(|| SecretError::NoCredentialsDirectory(name.clone()))?;
                if name.contains('/') || name == ".." {
                    return Err(SecretError::BadCredentialName(name.clone()));
                }
                read(&dir.join(name))?
            }
        };
        // Files written with `echo` end in a newline that is never part of
        // the secret.
        let trimmed = raw.trim_end_matches(['\n', '\r']);
        if trimmed.is_empty() {
            return Err(SecretError::Empty(self.describe()));
        }
        Ok(Secret(trimmed.to_owned()))
    }
}

fn read(path: &Path) -> Result<String, SecretError> {
    std::fs::read_to_string(path).map_err(|e| SecretError::Read {
        path: path.to_owned(),
        reason: e.to_string(),
    })
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SecretError {
    #[error("environment variable {0} is not set")]
    EnvUnset(String),
    #[error("environment variable {0} is not valid UTF-8")]
    EnvNotUnicode(String),
    #[error("cannot read {path}: {reason}", path = .path.display())]
    Read { path: PathBuf, reason: String },
    #[error(
        "systemd credential {0} asked for, but CREDENTIALS_DIRECTORY is not set (not running under systemd with LoadCredential=?)"
    )]
    NoCredentialsDirectory(String),
    #[error("credential name {0:?} must be a plain file name")]
    BadCredentialName(String),
    #[error("{0} is empty")]
    Empty(String),
}

/// A resolved secret. Debug and Display print `***`.
#[derive(Clone, PartialEq, Eq)]
pub struct Secret(String);

impl Secret {
    /// A secret typed in (`nuni setup`), not read from its source.
    pub fn typed(s: String) -> Secret {
        Secret(s)
    }

    pub fn expose(&self) -> &str {
        &self.0
    }
}

impl fmt::Debug for Secret {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Secret(***)")
    }
}

impl fmt::Display for Secret {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("***")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_and_credential_sources_trim_the_newline_and_never_print() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("api-token"), "s3cret-token\n").unwrap();
        let from_file = SecretSource::File(dir.path().join("api-token"))
            .resolve(None)
            .unwrap();
        assert_eq!(from_file.expose(), "s3cret-token");
        let from_cred = SecretSource::Credential("api-token".into())
            .resolve(Some(dir.path()))
            .unwrap();
        assert_eq!(from_cred, from_file);
        assert_eq!(format!("{from_file:?} {from_file}"), "Secret(***) ***");
        let inline = SecretSource::Value("hunter2".into());
        assert!(!format!("{inline:?}").contains("hunter2"));
    }

    #[test]
    fn missing_sources_say_what_is_missing() {
        let err = SecretSource::Env("NUNI_TEST_SURELY_UNSET_VAR".into())
            .resolve(None)
            .unwrap_err();
        assert_eq!(
            err.to_string(),
            "environment variable NUNI_TEST_SURELY_UNSET_VAR is not set"
        );
        let err = SecretSource::File("/nonexistent/nuni/token".into())
            .resolve(None)
            .unwrap_err();
        assert!(
            err.to_string()
                .starts_with("cannot read /nonexistent/nuni/token: "),
            "{err}"
        );
        let err = SecretSource::Credential("x".into())
            .resolve(None)
            .unwrap_err();
        assert!(
            err.to_string().contains("CREDENTIALS_DIRECTORY is not set"),
            "{err}"
        );
        let dir = tempfile::tempdir().unwrap();
        let err = SecretSource::Credential("../etc/shadow".into())
            .resolve(Some(dir.path()))
            .unwrap_err();
        assert_eq!(err, SecretError::BadCredentialName("../etc/shadow".into()));
        std::fs::write(dir.path().join("empty"), "\n").unwrap();
        let err = SecretSource::File(dir.path().join("empty"))
            .resolve(None)
            .unwrap_err();
        assert!(matches!(err, SecretError::Empty(_)));
    }
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum KeyError {
    #[error(
        "a signing secret must look like whsec_ followed by base64 (as the receiver's dashboard shows it)"
    )]
    NotBase64,
    #[error(
        "the signing secret decodes to {0} bytes; use at least 24 (Standard Webhooks recommends 24 to 64)"
    )]
    TooShort(usize),
}

/// The key bytes of a webhook signing secret: `whsec_<base64>` (the
/// Standard Webhooks form) or bare base64, as the reference libraries take
/// it, at least 24 bytes. Checked here, when the secrets are resolved;
/// `alert::sign::WebhookKey` signs with them.
pub fn webhook_key_bytes(secret: &str) -> Result<Vec<u8>, KeyError> {
    use base64::Engine as _;
    let b64 = secret
        .trim()
        .strip_prefix("whsec_")
        .unwrap_or(secret.trim());
    let key = base64::engine::general_purpose::STANDARD
        .decode(b64)
        .map_err(|_| KeyError::NotBase64)?;
    if key.len() < 24 {
        return Err(KeyError::TooShort(key.len()));
    }
    Ok(key)
}
