//! The Tapo local API's cryptography, pure and deterministic given its
//! random inputs, so that the protocol notes' vectors pin every formula:
//! the encrypt_type 3 digests and AES-128-CBC passthrough, the TPAP
//! SPAKE2+ prover (P-256) and its AES-128-CCM frames, and the ONVIF
//! WS-Security digest.
//!
//! The formulas are the devices', not ours: fixed IVs, MD5 and SHA-1 are
//! what the firmware speaks. They protect a loopback-grade LAN session; the
//! TLS underneath is the outer layer.

use aes::Aes128;
use base64::Engine as _;
use base64::engine::general_purpose::STANDARD as B64;
use cbc::cipher::{BlockModeDecrypt, BlockModeEncrypt, KeyIvInit, block_padding::Pkcs7};
use ccm::aead::AeadInOut;
use hmac::{Hmac, KeyInit as _, Mac};
use md5::Md5;
use p256::elliptic_curve::ops::Reduce;
use p256::elliptic_curve::sec1::{FromSec1Point, ToSec1Point};
use p256::{AffinePoint, FieldBytes, ProjectivePoint, Scalar};
use sha1::Sha1;
use sha2::{Digest, Sha256};

pub fn hex_upper(bytes: &[u8]) -> String {
    use std::fmt::Write;
    bytes.iter().fold(String::new(), |mut s, b| {
        let _ = write!(s, "{b:02X}");
        s
    })
}

pub fn hex_lower(bytes: &[u8]) -> String {
    hex_upper(bytes).to_ascii_lowercase()
}

pub fn sha256_hex(s: &str) -> String {
    hex_upper(&Sha256::digest(s.as_bytes()))
}

pub fn md5_hex(s: &str) -> String {
    hex_upper(&Md5::digest(s.as_bytes()))
}

pub fn sha1_hex_lower(s: &str) -> String {
    hex_lower(&Sha1::digest(s.as_bytes()))
}

/// `n` random bytes from the OS. A failing OS RNG is not recoverable in a
/// way that keeps the protocol secure, so it surfaces as an error.
pub fn random(n: usize) -> Result<Vec<u8>, getrandom::Error> {
    let mut v = vec![0u8; n];
    getrandom::fill(&mut v)?;
    Ok(v)
}

// ---------------------------------------------------------------------------
// encrypt_type 3 ("secure login")

/// The two password hashes a camera may have stored, in the order clients
/// try them.
pub fn password_hashes(password: &str) -> [String; 2] {
    [sha256_hex(password), md5_hex(password)]
}

/// The camera's proof that it knows the password hash `h`.
pub fn device_confirm(cnonce: &str, h: &str, nonce: &str) -> String {
    format!(
        "{}{nonce}{cnonce}",
        sha256_hex(&format!("{cnonce}{h}{nonce}"))
    )
}

/// Our proof; note the different order from [`device_confirm`].
pub fn digest_passwd(cnonce: &str, h: &str, nonce: &str) -> String {
    format!(
        "{}{cnonce}{nonce}",
        sha256_hex(&format!("{h}{cnonce}{nonce}"))
    )
}

/// Which of the two hashes the camera used, if either.
pub fn matching_hash(password: &str, cnonce: &str, nonce: &str, confirm: &str) -> Option<String> {
    password_hashes(password)
        .into_iter()
        .find(|h| device_confirm(cnonce, h, nonce).eq_ignore_ascii_case(confirm))
}

/// Keys of one encrypt_type 3 session.
#[derive(Clone, PartialEq, Eq)]
pub struct SecureKeys {
    pub lsk: [u8; 16],
    pub ivb: [u8; 16],
    pub tag_prefix: String,
}

impl std::fmt::Debug for SecureKeys {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SecureKeys(***)")
    }
}

impl SecureKeys {
    pub fn derive(cnonce: &str, h: &str, nonce: &str) -> SecureKeys {
        let hashed_key = sha256_hex(&format!("{cnonce}{h}{nonce}"));
        let first16 = |label: &str| {
            let d = Sha256::digest(format!("{label}{cnonce}{nonce}{hashed_key}").as_bytes());
            let mut k = [0u8; 16];
            k.copy_from_slice(&d[..16]);
            k
        };
        SecureKeys {
            lsk: first16("lsk"),
            ivb: first16("ivb"),
            tag_prefix: sha256_hex(&format!("{h}{cnonce}")),
        }
    }

    /// base64(AES-128-CBC(PKCS#7)) with the session's fixed IV.
    pub fn seal(&self, plain: &[u8]) -> String {
        let ct = cbc::Encryptor::<Aes128>::new(&self.lsk.into(), &self.ivb.into())
            .encrypt_padded_vec::<Pkcs7>(plain);
        B64.encode(ct)
    }

    /// `None` on bad base64 or bad padding: both mean the keys are stale.
    pub fn open(&self, sealed: &str) -> Option<Vec<u8>> {
        let ct = B64.decode(sealed.trim()).ok()?;
        cbc::Decryptor::<Aes128>::new(&self.lsk.into(), &self.ivb.into())
            .decrypt_padded_vec::<Pkcs7>(&ct)
            .ok()
    }

    /// `Tapo_tag` over the exact body bytes sent.
    pub fn tag(&self, body: &[u8], seq: u32) -> String {
        let mut h = Sha256::new();
        h.update(self.tag_prefix.as_bytes());
        h.update(body);
        h.update(seq.to_string().as_bytes());
        hex_upper(&h.finalize())
    }
}

// ---------------------------------------------------------------------------
// TPAP: SPAKE2+ on P-256 (RFC 9383 shape), then AES-128-CCM frames

/// RFC 9383's M and N for P-256, compressed SEC1.
pub const SPAKE_M: &str = "02886e2f97ace46e55ba9dd7242579f2993b64e16ef3dcab95afd497333d8fa12f";
pub const SPAKE_N: &str = "03d8bbd6c639c62937b04d997f38c3770719c629d7014d49a24b4f98baa1292b49";

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PakeError {
    #[error("the camera sent a point that is not on P-256")]
    BadPoint,
    #[error("unsupported password scheme from the camera: {0}")]
    Scheme(String),
}

fn hex_bytes(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap_or(0))
        .collect()
}

pub fn point(sec1: &[u8]) -> Result<ProjectivePoint, PakeError> {
    AffinePoint::from_sec1_bytes(sec1)
        .map(ProjectivePoint::from)
        .map_err(|_| PakeError::BadPoint)
}

pub fn spake_m() -> ProjectivePoint {
    point(&hex_bytes(SPAKE_M)).expect("RFC 9383 constant")
}

pub fn spake_n() -> ProjectivePoint {
    point(&hex_bytes(SPAKE_N)).expect("RFC 9383 constant")
}

pub fn encode(p: &ProjectivePoint) -> Vec<u8> {
    p.to_affine().to_sec1_point(false).as_bytes().to_vec()
}

/// Big-endian bytes reduced modulo the group order, whatever their length.
pub fn scalar_mod_n(bytes: &[u8]) -> Scalar {
    let base = Scalar::from(256u64);
    bytes.iter().fold(Scalar::ZERO, |acc, b| {
        acc * base + Scalar::from(u64::from(*b))
    })
}

pub fn random_scalar() -> Result<Scalar, getrandom::Error> {
    loop {
        let bytes = random(32)?;
        let s = <Scalar as Reduce<FieldBytes>>::reduce(
            &FieldBytes::try_from(bytes.as_slice()).expect("32 bytes"),
        );
        if s != Scalar::ZERO {
            return Ok(s);
        }
    }
}

/// The credential the camera's `extra_crypt` asks for, from a passcode.
pub fn tpap_credential(
    passcode: &str,
    extra: Option<&serde_json::Value>,
) -> Result<String, PakeError> {
    let Some(extra) = extra.filter(|e| !e.is_null()) else {
        return Ok(passcode.to_string());
    };
    let params = &extra["params"];
    match params["passwd_id"].as_i64() {
        Some(5) => {
            let prefix = params["passwd_prefix"].as_str().unwrap_or("$5$");
            sha256_crypt_string(passcode, prefix)
        }
        Some(2) => Ok(sha1_hex_lower(passcode)),
        None if extra["type"].is_null() => Ok(passcode.to_string()),
        other => Err(PakeError::Scheme(format!("passwd_id {other:?}"))),
    }
}

/// `$5$[rounds=N$]salt$hash`, the Drepper SHA-256-crypt string.
pub fn sha256_crypt_string(password: &str, prefix: &str) -> Result<String, PakeError> {
    let rest = prefix
        .strip_prefix("$5$")
        .ok_or_else(|| PakeError::Scheme(format!("prefix {prefix:?} is not $5$")))?;
    let mut parts = rest.split('$');
    let first = parts.next().unwrap_or("");
    let (rounds, salt, explicit) = match first.strip_prefix("rounds=") {
        Some(n) => {
            let n: u64 = n
                .parse()
                .map_err(|_| PakeError::Scheme(format!("rounds in {prefix:?}")))?;
            // The format allows 999,999,999 rounds; a camera asking for more
            // than a million is broken or hostile, and would stall the login.
            if n > 1_000_000 {
                return Err(PakeError::Scheme(format!("{n} rounds in {prefix:?}")));
            }
            (n.max(1000) as u32, parts.next().unwrap_or(""), true)
        }
        None => (5000, first, false),
    };
    let salt: String = salt.chars().take(16).collect();
    let params = sha_crypt::Params::new(rounds).map_err(|e| PakeError::Scheme(e.to_string()))?;
    let raw: [u8; 32] = sha_crypt::sha256_crypt(password.as_bytes(), salt.as_bytes(), params);
    let mut out = String::from("$5$");
    if explicit {
        out.push_str(&format!("rounds={rounds}$"));
    }
    out.push_str(&salt);
    out.push('$');
    out.push_str(&crypt_b64_sha256(&raw));
    Ok(out)
}

/// crypt(3)'s own base64 with SHA-256-crypt's byte permutation (the
/// crate gives the raw digest).
fn crypt_b64_sha256(h: &[u8; 32]) -> String {
    const ALPHABET: &[u8] = b"./0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz";
    const GROUPS: [(usize, usize, usize); 10] = [
        (0, 10, 20),
        (21, 1, 11),
        (12, 22, 2),
        (3, 13, 23),
        (24, 4, 14),
        (15, 25, 5),
        (6, 16, 26),
        (27, 7, 17),
        (18, 28, 8),
        (9, 19, 29),
    ];
    let mut out = String::with_capacity(43);
    let mut emit = |mut w: u32, n: usize| {
        for _ in 0..n {
            out.push(ALPHABET[(w & 0x3f) as usize] as char);
            w >>= 6;
        }
    };
    for (a, b, c) in GROUPS {
        emit(
            (u32::from(h[a]) << 16) | (u32::from(h[b]) << 8) | u32::from(h[c]),
            4,
        );
    }
    emit((u32::from(h[31]) << 8) | u32::from(h[30]), 3);
    out
}

/// w0 and w1 from the credential (both sides derive them the same way).
pub fn tpap_w(credential: &str, salt: &[u8], iterations: u32) -> (Scalar, Scalar) {
    let mut dk = [0u8; 80];
    pbkdf2::pbkdf2_hmac::<Sha256>(credential.as_bytes(), salt, iterations, &mut dk);
    (scalar_mod_n(&dk[..40]), scalar_mod_n(&dk[40..]))
}

fn lp(out: &mut Vec<u8>, b: &[u8]) {
    out.extend_from_slice(&(b.len() as u64).to_le_bytes());
    out.extend_from_slice(b);
}

/// What both sides derive once Z and V are known.
#[derive(Clone)]
pub struct PakeKeys {
    pub user_confirm: Vec<u8>,
    pub dev_confirm: Vec<u8>,
    pub session: TpapKeys,
}

/// Without its keys, passwords or handles: debug output may reach a log.
impl std::fmt::Debug for PakeKeys {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PakeKeys").finish_non_exhaustive()
    }
}

/// The transcript hash and everything derived from it.
pub fn pake_keys(
    user_random: &[u8],
    dev_random: &[u8],
    x_share: &ProjectivePoint,
    y_share: &ProjectivePoint,
    z: &ProjectivePoint,
    v: &ProjectivePoint,
    w0: &Scalar,
) -> PakeKeys {
    let mut ctx = Sha256::new();
    ctx.update(b"PAKE V1");
    ctx.update(user_random);
    ctx.update(dev_random);
    let context = ctx.finalize();
    let mut tt = Vec::with_capacity(600);
    lp(&mut tt, &context);
    lp(&mut tt, b"");
    lp(&mut tt, b"");
    lp(&mut tt, &encode(&spake_m()));
    lp(&mut tt, &encode(&spake_n()));
    let x_enc = encode(x_share);
    let y_enc = encode(y_share);
    lp(&mut tt, &x_enc);
    lp(&mut tt, &y_enc);
    lp(&mut tt, &encode(z));
    lp(&mut tt, &encode(v));
    lp(&mut tt, &w0.to_bytes());
    let ke = Sha256::digest(&tt);
    let hk = hkdf::Hkdf::<Sha256>::new(Some(&[0u8; 32]), &ke);
    let mut conf = [0u8; 64];
    hk.expand(b"ConfirmationKeys", &mut conf)
        .expect("64 bytes is a valid HKDF length");
    let hmac = |key: &[u8], msg: &[u8]| {
        let mut m = <Hmac<Sha256>>::new_from_slice(key).expect("any HMAC key length");
        m.update(msg);
        m.finalize().into_bytes().to_vec()
    };
    let mut shared = [0u8; 32];
    hk.expand(b"SharedKey", &mut shared)
        .expect("32 bytes is a valid HKDF length");
    let derive = |salt: &[u8], info: &[u8]| {
        let mut out = [0u8; 32];
        hkdf::Hkdf::<Sha256>::new(Some(salt), &shared)
            .expand(info, &mut out)
            .expect("32 bytes is a valid HKDF length");
        out
    };
    let key = derive(b"tp-kdf-salt-aes128-key", b"tp-kdf-info-aes128-key");
    let iv = derive(b"tp-kdf-salt-aes128-iv", b"tp-kdf-info-aes128-iv");
    let mut session = TpapKeys {
        key: [0; 16],
        nonce: [0; 12],
    };
    session.key.copy_from_slice(&key[..16]);
    session.nonce.copy_from_slice(&iv[..12]);
    PakeKeys {
        user_confirm: hmac(&conf[..32], &y_enc),
        dev_confirm: hmac(&conf[32..], &x_enc),
        session,
    }
}

/// The client (prover) half: our share X for a fresh random x.
pub struct Prover {
    pub x: Scalar,
    pub w0: Scalar,
    pub w1: Scalar,
    pub share: ProjectivePoint,
}

/// Without its keys, passwords or handles: debug output may reach a log.
impl std::fmt::Debug for Prover {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Prover").finish_non_exhaustive()
    }
}

impl Prover {
    pub fn new(w0: Scalar, w1: Scalar, x: Scalar) -> Prover {
        let share = ProjectivePoint::GENERATOR * x + spake_m() * w0;
        Prover { x, w0, w1, share }
    }

    /// Given the camera's share Y: Z, V and the keys.
    pub fn finish(
        &self,
        user_random: &[u8],
        dev_random: &[u8],
        dev_share: &[u8],
    ) -> Result<PakeKeys, PakeError> {
        let y = point(dev_share)?;
        let unblinded = y - spake_n() * self.w0;
        let z = unblinded * self.x;
        let v = unblinded * self.w1;
        Ok(pake_keys(
            user_random,
            dev_random,
            &self.share,
            &y,
            &z,
            &v,
            &self.w0,
        ))
    }
}

/// Keys of a TPAP data channel.
#[derive(Clone, PartialEq, Eq)]
pub struct TpapKeys {
    pub key: [u8; 16],
    pub nonce: [u8; 12],
}

impl std::fmt::Debug for TpapKeys {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("TpapKeys(***)")
    }
}

type Ccm128 = ccm::Ccm<Aes128, ccm::consts::U16, ccm::consts::U12>;

impl TpapKeys {
    fn nonce_for(&self, seq: u32) -> [u8; 12] {
        let mut n = [0u8; 12];
        n[..8].copy_from_slice(&self.nonce[..8]);
        n[8..].copy_from_slice(&seq.to_be_bytes());
        n
    }

    /// `u32_be(seq) || ciphertext || tag16`.
    pub fn seal(&self, seq: u32, plain: &[u8]) -> Vec<u8> {
        let cipher = Ccm128::new(&self.key.into());
        let mut buf = plain.to_vec();
        let tag = cipher
            .encrypt_inout_detached(&self.nonce_for(seq).into(), b"", buf.as_mut_slice().into())
            .expect("CCM accepts any message shorter than 2^32 bytes");
        let mut out = Vec::with_capacity(4 + buf.len() + 16);
        out.extend_from_slice(&seq.to_be_bytes());
        out.extend_from_slice(&buf);
        out.extend_from_slice(&tag);
        out
    }

    /// The frame's seq and plaintext; `None` if it is short or forged.
    pub fn open(&self, frame: &[u8]) -> Option<(u32, Vec<u8>)> {
        if frame.len() < 20 {
            return None;
        }
        let seq = u32::from_be_bytes(frame[..4].try_into().ok()?);
        let (ct, tag) = frame[4..].split_at(frame.len() - 20);
        let mut buf = ct.to_vec();
        Ccm128::new(&self.key.into())
            .decrypt_inout_detached(
                &self.nonce_for(seq).into(),
                b"",
                buf.as_mut_slice().into(),
                tag.try_into().ok()?,
            )
            .ok()?;
        Some((seq, buf))
    }
}

// ---------------------------------------------------------------------------
// ONVIF WS-Security UsernameToken

/// `base64(SHA1(nonce || created || password))`.
pub fn ws_digest(nonce: &[u8], created: &str, password: &str) -> String {
    let mut h = Sha1::new();
    h.update(nonce);
    h.update(created.as_bytes());
    h.update(password.as_bytes());
    B64.encode(h.finalize())
}

#[cfg(test)]
mod tests;
