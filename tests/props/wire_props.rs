//! What a camera or a receiver sends, as bytes, into the pure decoders:
//! sealed Tapo frames (secure login's AES-CBC, TPAP's AES-CCM), the
//! camera's SPAKE2+ share, and stream URLs as an installer types them.
//! Nothing panics; a forged or damaged frame is refused, a sealed one
//! opens to what was sealed.

use nuni::camera::crypto::{self, SecureKeys, TpapKeys};
use nuni::source::url;
use proptest::prelude::*;

fn tpap_keys() -> impl Strategy<Value = TpapKeys> {
    (any::<[u8; 16]>(), any::<[u8; 12]>()).prop_map(|(key, nonce)| TpapKeys { key, nonce })
}

proptest! {
    #[test]
    fn tpap_frames_open_only_as_sealed(keys in tpap_keys(), seq in any::<u32>(), plain in prop::collection::vec(any::<u8>(), 0..200), junk in prop::collection::vec(any::<u8>(), 0..80), flip in any::<prop::sample::Index>()) {
        prop_assert!(keys.open(&junk).is_none() || junk.len() >= 20);
        let sealed = keys.seal(seq, &plain);
        prop_assert_eq!(keys.open(&sealed), Some((seq, plain.clone())));
        // One bit changed anywhere: refused (the tag covers the seq too).
        let mut bad = sealed.clone();
        let i = flip.index(bad.len());
        bad[i] ^= 1;
        prop_assert_eq!(keys.open(&bad), None);
        // Cut short: refused.
        prop_assert_eq!(keys.open(&sealed[..sealed.len() - 1]), None);
    }

    #[test]
    fn secure_frames_open_only_as_sealed(cnonce in "[0-9A-F]{16}", nonce in "[0-9A-F]{16}", plain in prop::collection::vec(any::<u8>(), 0..200), junk in "\\PC{0,80}") {
        let keys = SecureKeys::derive(&cnonce, &crypto::sha256_hex("pw"), &nonce);
        let _ = keys.open(&junk);
        let sealed = keys.seal(&plain);
        prop_assert_eq!(keys.open(&sealed), Some(plain));
    }

    #[test]
    fn a_camera_share_of_any_bytes_is_a_point_or_an_error(
        junk in prop::collection::vec(any::<u8>(), 0..80),
        which in any::<bool>(),
        at in any::<prop::sample::Index>(),
        xor in 1u8..,
    ) {
        let _ = crypto::point(&junk);
        // A real share, and the same with one byte damaged: read back as
        // written, or refused.
        let good = crypto::encode(&if which { crypto::spake_m() } else { crypto::spake_n() });
        prop_assert_eq!(crypto::point(&good).map(|p| crypto::encode(&p)).ok(), Some(good.clone()));
        let mut bad = good.clone();
        let i = at.index(bad.len());
        bad[i] ^= xor;
        if let Ok(p) = crypto::point(&bad) {
            prop_assert_eq!(crypto::encode(&p), bad);
        }
    }

    #[test]
    fn stream_urls_never_panic_and_never_show_the_password(u in "\\PC{0,60}", user in "[a-z]{1,8}", host in "[a-z0-9.]{1,20}", pw in "[A-Za-z0-9!#%]{6,16}") {
        let _ = url::redact(&u);
        let _ = url::is_file(&u);
        let _ = url::with_password(&u, Some(&pw));
        let typed = format!("rtsp://{user}@{host}:554/stream2");
        if let Ok(full) = url::with_password(&typed, Some(&pw)) {
            prop_assert!(!url::redact(&full).contains(&pw), "{}", url::redact(&full));
            prop_assert!(!url::is_file(&full));
        }
    }
}
