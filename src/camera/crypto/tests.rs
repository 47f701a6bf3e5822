//! Vectors from the protocol notes (tapo-protocol.md §2.3, §4.1), computed
//! there independently and cross-checked against python-kasa, plus glibc's
//! published SHA-256-crypt vectors.

use super::*;

const PW: &str = "cloudpass123";
const CN: &str = "0123456789ABCDEF";
const NN: &str = "FEDCBA9876543210";

#[test]
fn password_hashes_match_the_notes() {
    let [sha, md5] = password_hashes(PW);
    assert_eq!(
        sha,
        "217E7C54124FE4B75A52240905D6A1314AC63BD6CAA8D7CDE1A970487BE5053F"
    );
    assert_eq!(md5, "0221CFA15D5B264777BD059AEA6E450C");
}

#[test]
fn device_confirm_and_digest_for_both_hash_kinds() {
    let [sha, md5] = password_hashes(PW);
    assert_eq!(
        device_confirm(CN, &sha, NN),
        "2969B4559CD62723665CFA34BB8ACB13B7F7B7C77E78C6B457127A8988477571FEDCBA98765432100123456789ABCDEF"
    );
    assert_eq!(
        device_confirm(CN, &md5, NN),
        "02C96929E6E757F943E0D3F9085184DA6E9887CA479C0573CB9C2E911DDA67FAFEDCBA98765432100123456789ABCDEF"
    );
    assert_eq!(
        digest_passwd(CN, &sha, NN),
        "498B59F071B4384E2C62E62358A6D9C7C09ED327AE29AA03665265C1923A84130123456789ABCDEFFEDCBA9876543210"
    );
    assert_eq!(
        digest_passwd(CN, &md5, NN),
        "9D7E7F613D23BCACA3A866926A276EAAB07FDB087B2513B1DE651A61767754030123456789ABCDEFFEDCBA9876543210"
    );
}

#[test]
fn the_camera_hash_is_found_from_its_confirmation_and_a_wrong_password_fails() {
    let [_, md5] = password_hashes(PW);
    let dc = device_confirm(CN, &md5, NN);
    assert_eq!(matching_hash(PW, CN, NN, &dc), Some(md5));
    assert_eq!(matching_hash("not-it", CN, NN, &dc), None);
    assert_eq!(matching_hash(PW, CN, NN, ""), None);
}

#[test]
fn session_keys_match_the_notes() {
    let [sha, md5] = password_hashes(PW);
    let k = SecureKeys::derive(CN, &sha, NN);
    assert_eq!(hex_lower(&k.lsk), "1488239e8812bca5e1f474fef533172e");
    assert_eq!(hex_lower(&k.ivb), "6c033d90894e1d996d0cf789c4cd4644");
    let k = SecureKeys::derive(CN, &md5, NN);
    assert_eq!(hex_lower(&k.lsk), "e9c30373e6cf26fe96deb50743457cd9");
    assert_eq!(hex_lower(&k.ivb), "88b8032c980a6b88b37a3e868e9941e2");
}

const INNER: &str = r#"{"method":"multipleRequest","params":{"requests":[{"method":"getLensMaskConfig","params":{"lens_mask":{"name":["lens_mask_info"]}}}]}}"#;
const SEALED: &str = "D/QdEOYYN1fsf6QeUYjFLozIocqDFv2M1Fw9OzhWeMuMlUeB7xjcaNvaPL1Z97oneWFnrPTN58pAjGFnxRKz37sj1xT6uNLVwN34toFYyUV+WhOMIFhnlWwJeo+8FLyxGBokA09PlMcBlmZu723e2FtynrcHJybCkf9xFxusDq4yRe694f6SXm7MS7HXdc4o";

#[test]
fn passthrough_ciphertext_and_tag_match_the_notes() {
    let [sha, _] = password_hashes(PW);
    let k = SecureKeys::derive(CN, &sha, NN);
    assert_eq!(k.seal(INNER.as_bytes()), SEALED);
    assert_eq!(k.open(SEALED).as_deref(), Some(INNER.as_bytes()));
    let body = format!(r#"{{"method":"securePassthrough","params":{{"request":"{SEALED}"}}}}"#);
    assert_eq!(
        k.tag(body.as_bytes(), 100),
        "9E5646FFA3AC923E9009145F796C982D0F99D26C47C76514E3990BBF2C42EFFD"
    );
    assert_ne!(k.tag(body.as_bytes(), 101), k.tag(body.as_bytes(), 100));
}

#[test]
fn stale_keys_fail_to_open_rather_than_yield_garbage() {
    let [sha, md5] = password_hashes(PW);
    let stale = SecureKeys::derive(CN, &md5, NN);
    let fresh = SecureKeys::derive(CN, &sha, NN);
    // One wrong key in 256 decrypts to valid padding by chance; this one
    // does not, and the point is that `open` reports it rather than panics.
    assert_eq!(stale.open(&fresh.seal(INNER.as_bytes())), None);
    assert_eq!(fresh.open("not base64!"), None);
    assert_eq!(fresh.open(""), None);
}

#[test]
fn ws_security_digest_matches_the_notes() {
    let nonce = B64.decode("AAECAwQFBgcICQoLDA0ODw==").unwrap();
    assert_eq!(
        ws_digest(&nonce, "2026-01-02T03:04:05Z", "campass"),
        "az+eDSscS0UGzAjPRY7gIhtF0xg="
    );
}

#[test]
fn sha256_crypt_matches_glibc_and_openssl() {
    assert_eq!(
        sha256_crypt_string("Hello world!", "$5$saltstring").unwrap(),
        "$5$saltstring$5B8vYYiY.CVt1RlTTf8KbXBH3hsxY/GNooZaBBGWEc5"
    );
    assert_eq!(
        sha256_crypt_string("Hello world!", "$5$rounds=10000$saltstringsaltstring").unwrap(),
        "$5$rounds=10000$saltstringsaltst$3xv.VbSHBb41AL9AvLeujZkZRBAwqFMz2.opqey6IcA"
    );
    assert!(sha256_crypt_string("x", "$6$salt").is_err());
}

#[test]
fn extra_crypt_selects_the_credential() {
    let pass = "0221cfa15d5b264777bd059aea6e450c";
    assert_eq!(tpap_credential(pass, None).unwrap(), pass);
    let sha1 = serde_json::json!({"type":"password_shadow","params":{"passwd_id":2}});
    assert_eq!(
        tpap_credential(pass, Some(&sha1)).unwrap(),
        sha1_hex_lower(pass)
    );
    let crypt = serde_json::json!({"type":"password_shadow","params":{"passwd_id":5,"passwd_prefix":"$5$abc"}});
    assert!(
        tpap_credential(pass, Some(&crypt))
            .unwrap()
            .starts_with("$5$abc$")
    );
    let odd = serde_json::json!({"type":"password_shadow","params":{"passwd_id":9}});
    assert!(tpap_credential(pass, Some(&odd)).is_err());
}

#[test]
fn scalar_reduction_is_modular() {
    // n itself reduces to zero; n + 1 to one.
    let n = hex_bytes("ffffffff00000000ffffffffffffffffbce6faada7179e84f3b9cac2fc632551");
    assert_eq!(scalar_mod_n(&n), Scalar::ZERO);
    let mut n1 = vec![0u8; 8];
    n1.extend_from_slice(&n);
    *n1.last_mut().unwrap() += 1;
    assert_eq!(scalar_mod_n(&n1), Scalar::ONE);
}

/// The verifier side as RFC 9383 writes it (L = w1·G, Y = y·G + w0·N,
/// Z = y·(X − w0·M), V = y·L): it must reach the prover's keys, and a
/// wrong password must not.
#[test]
fn prover_and_verifier_agree_only_with_the_same_password() {
    let salt = b"0123456789abcdef";
    let (w0, w1) = tpap_w("right", salt, 1000);
    let prover = Prover::new(w0, w1, random_scalar().unwrap());
    let y = random_scalar().unwrap();
    let y_share = ProjectivePoint::GENERATOR * y + spake_n() * w0;
    let z = (prover.share - spake_m() * w0) * y;
    let v = (ProjectivePoint::GENERATOR * w1) * y;
    let (ur, dr) = (random(32).unwrap(), random(32).unwrap());
    let dev = pake_keys(&ur, &dr, &prover.share, &y_share, &z, &v, &w0);
    let ours = prover.finish(&ur, &dr, &encode(&y_share)).unwrap();
    assert_eq!(ours.user_confirm, dev.user_confirm);
    assert_eq!(ours.dev_confirm, dev.dev_confirm);
    assert_eq!(ours.session, dev.session);

    let (bw0, bw1) = tpap_w("wrong", salt, 1000);
    let bad = Prover::new(bw0, bw1, random_scalar().unwrap());
    let z = (bad.share - spake_m() * w0) * y;
    let v = (ProjectivePoint::GENERATOR * w1) * y;
    let dev = pake_keys(&ur, &dr, &bad.share, &y_share, &z, &v, &w0);
    let theirs = bad.finish(&ur, &dr, &encode(&y_share)).unwrap();
    assert_ne!(theirs.dev_confirm, dev.dev_confirm);
}

#[test]
fn ccm_frames_round_trip_and_reject_tampering() {
    let k = TpapKeys {
        key: [7; 16],
        nonce: [9; 12],
    };
    let frame = k.seal(42, INNER.as_bytes());
    assert_eq!(&frame[..4], &42u32.to_be_bytes());
    assert_eq!(frame.len(), 4 + INNER.len() + 16);
    assert_eq!(k.open(&frame), Some((42, INNER.as_bytes().to_vec())));
    let mut bad = frame.clone();
    bad[10] ^= 1;
    assert_eq!(k.open(&bad), None);
    // The seq is part of the nonce: a replayed body under another seq fails.
    let mut moved = frame;
    moved[3] = 43;
    assert_eq!(k.open(&moved), None);
    assert_eq!(k.open(&[0; 19]), None);
}

#[test]
fn a_point_off_the_curve_is_an_error_not_a_panic() {
    assert_eq!(point(&[4; 65]).err(), Some(PakeError::BadPoint));
    assert_eq!(point(b"").err(), Some(PakeError::BadPoint));
}

#[test]
fn an_absurd_round_count_is_refused_not_computed() {
    assert!(sha256_crypt_string("x", "$5$rounds=999999999$salt").is_err());
}

proptest::proptest! {
    /// Whatever a camera (or anything pretending to be one) sends, opening
    /// it is an answer or `None`, never a panic.
    #[test]
    fn opening_arbitrary_replies_never_panics(bytes in proptest::collection::vec(proptest::num::u8::ANY, 0..200), text in ".{0,200}") {
        let k = TpapKeys { key: [1; 16], nonce: [2; 12] };
        let _ = k.open(&bytes);
        let s = SecureKeys::derive(CN, "H", NN);
        let _ = s.open(&text);
        let _ = point(&bytes);
        let _ = sha256_crypt_string("pw", &text);
        let _ = tpap_credential("pw", serde_json::from_str(&text).ok().as_ref());
    }
}
