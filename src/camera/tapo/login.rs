//! Logging in to the camera: the three generations (TPAP, encrypt_type 3,
//! legacy MD5), detected once, every login-phase request through the
//! circuit breaker.

use super::*;
use crate::camera::breaker::Refusal;

impl Tapo {
    /// One login-phase POST to `/`, through the breaker.
    async fn login_post(&self, st: &mut State, body: Value) -> Result<(u16, Value), TapoError> {
        let now = Instant::now();
        st.breaker.permit(now).map_err(|r| match r {
            Refusal::LockedOut(d) => TapoError::LockedOut(d.as_secs().max(1)),
            Refusal::Paused(d) => TapoError::LoginPaused(d.as_secs().max(1)),
        })?;
        let r = match self
            .https
            .post(
                "/",
                "application/json; charset=UTF-8",
                &[],
                serde_json::to_vec(&body).expect("JSON values serialize"),
            )
            .await
        {
            Ok(r) => r,
            Err(e @ TransportError::Connect { .. }) => {
                // A camera that is off or rebooting never saw it.
                st.breaker.refund();
                return Err(e.into());
            }
            Err(e) => return Err(e.into()),
        };
        let v = if r.body.is_empty() {
            json!({"error_code": if r.status == 200 { 0 } else { -(r.status as i64) }})
        } else {
            parse(&r.body)?
        };
        if let Some(secs) = sec_left(&v) {
            st.breaker.locked_out(Instant::now(), secs);
            warn!(seconds = secs, "the camera is blocking logins");
            return Err(TapoError::LockedOut(secs));
        }
        Ok((r.status, v))
    }

    pub(super) async fn login(&self, st: &mut State) -> Result<Session, TapoError> {
        let result = match st.kind.or(self.cfg.login) {
            Some(LoginKind::Tpap) => self.tpap_login(st).await,
            Some(LoginKind::Secure) => self.secure_login(st).await,
            Some(LoginKind::Legacy) => self.legacy_login(st).await,
            None => self.detect_and_login(st).await,
        };
        match &result {
            Ok(s) => {
                st.breaker.succeeded();
                info!(camera = %self.addr(), login = %s.kind, "logged in to the camera");
            }
            Err(TapoError::Transport(_) | TapoError::LockedOut(_) | TapoError::LoginPaused(_)) => {}
            Err(_) => st.breaker.failed(Instant::now()),
        }
        result
    }

    /// Discover, then the encrypt_type 3 challenge (which doubles as the
    /// first step of that login): two requests before the real login.
    async fn detect_and_login(&self, st: &mut State) -> Result<Session, TapoError> {
        let (_, d) = self
            .login_post(
                st,
                json!({"method": "login", "params": {"sub_method": "discover"}}),
            )
            .await?;
        let tpap = &d["result"]["tpap"];
        if tpap["pake"]
            .as_array()
            .is_some_and(|p| p.iter().any(|x| x == 2))
        {
            st.tpap_user_hash = Some(tpap["user_hash_type"].as_i64().unwrap_or(0));
            return self.tpap_login(st).await;
        }
        let cnonce = self.cnonce()?;
        let (_, c) = self.login_post(st, self.challenge(&cnonce)).await?;
        if Self::offers_secure(&c) {
            return self.secure_finish(st, &cnonce, &c).await;
        }
        if code(&c) == -40211 {
            // Either TPAP firmware that does not announce itself in
            // discover, or secure firmware with Third-Party Compatibility
            // off: if TPAP fails too, say the latter.
            st.tpap_user_hash = Some(0);
            return match self.tpap_login(st).await {
                Err(
                    e @ (TapoError::BadPassword
                    | TapoError::LockedOut(_)
                    | TapoError::LoginPaused(_)
                    | TapoError::Transport(_)),
                ) => Err(e),
                Err(_) => Err(TapoError::ThirdPartyOff),
                ok => ok,
            };
        }
        if matches!(c["result"]["data"]["code"].as_i64(), Some(-40411 | -60502)) {
            return Err(TapoError::BadUsername(self.cfg.username.clone()));
        }
        self.legacy_login(st).await
    }

    fn cnonce(&self) -> Result<String, TapoError> {
        crypto::random(8)
            .map(|b| crypto::hex_upper(&b))
            .map_err(|e| TapoError::Random(e.to_string()))
    }

    fn challenge(&self, cnonce: &str) -> Value {
        json!({"method": "login", "params": {"cnonce": cnonce, "encrypt_type": "3",
            "username": self.cfg.username}})
    }

    fn offers_secure(c: &Value) -> bool {
        code(c) == -40413
            && c["result"]["data"]["encrypt_type"]
                .as_array()
                .is_some_and(|a| a.iter().any(|t| t == "3"))
    }

    async fn secure_login(&self, st: &mut State) -> Result<Session, TapoError> {
        let cnonce = self.cnonce()?;
        let (_, c) = self.login_post(st, self.challenge(&cnonce)).await?;
        if code(&c) == -40211 {
            return Err(TapoError::ThirdPartyOff);
        }
        if !Self::offers_secure(&c) {
            return Err(Self::refusal(&c, &self.cfg.username));
        }
        self.secure_finish(st, &cnonce, &c).await
    }

    async fn secure_finish(
        &self,
        st: &mut State,
        cnonce: &str,
        c: &Value,
    ) -> Result<Session, TapoError> {
        let data = &c["result"]["data"];
        let nonce = data["nonce"]
            .as_str()
            .ok_or_else(|| TapoError::Protocol("challenge without nonce".into()))?;
        let confirm = data["device_confirm"].as_str().unwrap_or("");
        let Some(h) = crypto::matching_hash(&self.cfg.password, cnonce, nonce, confirm) else {
            return Err(TapoError::BadPassword);
        };
        let body = json!({"method": "login", "params": {"cnonce": cnonce, "encrypt_type": "3",
            "digest_passwd": crypto::digest_passwd(cnonce, &h, nonce), "username": self.cfg.username}});
        let (_, r) = self.login_post(st, body).await?;
        if code(&r) != 0 {
            return Err(Self::refusal(&r, &self.cfg.username));
        }
        let res = &r["result"];
        Self::owner(res)?;
        Ok(Session {
            kind: LoginKind::Secure,
            stok: Self::stok(res)?,
            seq: start_seq(res),
            secure: Some(SecureKeys::derive(cnonce, &h, nonce)),
            tpap: None,
        })
    }

    async fn legacy_login(&self, st: &mut State) -> Result<Session, TapoError> {
        let body = json!({"method": "login", "params": {"hashed": true,
            "password": crypto::md5_hex(&self.cfg.password), "username": self.cfg.username}});
        let (status, r) = self.login_post(st, body).await?;
        if code(&r) == -40211 {
            return Err(TapoError::ThirdPartyOff);
        }
        if code(&r) != 0 || status == 401 {
            return Err(Self::refusal(&r, &self.cfg.username));
        }
        let res = &r["result"];
        Self::owner(res)?;
        Ok(Session {
            kind: LoginKind::Legacy,
            stok: Self::stok(res)?,
            seq: 0,
            secure: None,
            tpap: None,
        })
    }

    async fn tpap_login(&self, st: &mut State) -> Result<Session, TapoError> {
        let hash_type = match st.tpap_user_hash {
            Some(h) => h,
            None => {
                // Pinned to TPAP without detection: discover once for the
                // username form.
                let (_, d) = self
                    .login_post(
                        st,
                        json!({"method": "login", "params": {"sub_method": "discover"}}),
                    )
                    .await?;
                let h = d["result"]["tpap"]["user_hash_type"].as_i64().unwrap_or(0);
                st.tpap_user_hash = Some(h);
                h
            }
        };
        let user = if hash_type == 1 {
            crypto::sha256_hex("admin")
        } else {
            crypto::hex_lower(&<md5::Md5 as sha2::Digest>::digest(b"admin"))
        };
        let passcodes = [
            crypto::hex_lower(&<md5::Md5 as sha2::Digest>::digest(
                self.cfg.password.as_bytes(),
            )),
            crypto::sha256_hex(&self.cfg.password),
        ];
        // A known-good passcode is tried twice, 2 s apart: some firmware
        // (C200 1.4.6) refuses the first share after a session ends and
        // accepts the same credential moments later. Without this, every
        // expiry there would read as a wrong password.
        let order: Vec<usize> = match st.tpap_passcode {
            Some(i) => vec![i, i],
            None => vec![0, 1],
        };
        let rnd = |e: getrandom::Error| TapoError::Random(e.to_string());
        for (attempt, i) in order.into_iter().enumerate() {
            if attempt == 1 && st.tpap_passcode.is_some() {
                tokio::time::sleep(Duration::from_secs(2)).await;
            }
            let user_random = crypto::random(32).map_err(rnd)?;
            let (_, reg) = self
                .login_post(
                    st,
                    json!({"method": "login", "params": {"sub_method": "pake_register",
                        "username": user, "user_random": B64.encode(&user_random),
                        "cipher_suites": [1], "encryption": ["aes_128_ccm"], "passcode_type": "userpw"}}),
                )
                .await?;
            if code(&reg) == -40211 {
                return Err(TapoError::ThirdPartyOff);
            }
            if code(&reg) != 0 {
                return Err(Self::refusal(&reg, &self.cfg.username));
            }
            let r = &reg["result"];
            let b64 = |k: &str| -> Result<Vec<u8>, TapoError> {
                r[k].as_str()
                    .and_then(|s| B64.decode(s).ok())
                    .ok_or_else(|| TapoError::Protocol(format!("pake_register without {k}")))
            };
            let (salt, dev_share, dev_random) =
                (b64("dev_salt")?, b64("dev_share")?, b64("dev_random")?);
            let iterations = r["iterations"]
                .as_u64()
                .filter(|n| (1..=1_000_000).contains(n))
                .ok_or_else(|| {
                    TapoError::Protocol("pake_register without sane iterations".into())
                })? as u32;
            // PBKDF2 and SHA-256-crypt are deliberately slow: off the
            // async workers.
            let (passcode, extra) = (passcodes[i].clone(), r.get("extra_crypt").cloned());
            let (w0, w1) = tokio::task::spawn_blocking(move || {
                crypto::tpap_credential(&passcode, extra.as_ref())
                    .map(|credential| crypto::tpap_w(&credential, &salt, iterations))
            })
            .await
            .map_err(|e| TapoError::Protocol(format!("key derivation: {e}")))?
            .map_err(|e| TapoError::Protocol(e.to_string()))?;
            let prover = crypto::Prover::new(w0, w1, crypto::random_scalar().map_err(rnd)?);
            let keys = prover
                .finish(&user_random, &dev_random, &dev_share)
                .map_err(|e| TapoError::Protocol(e.to_string()))?;
            let (_, share) = self
                .login_post(
                    st,
                    json!({"method": "login", "params": {"sub_method": "pake_share",
                        "user_share": B64.encode(crypto::encode(&prover.share)),
                        "user_confirm": B64.encode(&keys.user_confirm)}}),
                )
                .await?;
            if code(&share) == -40401 || share.get("result").is_none() {
                debug!(candidate = i, code = code(&share), "TPAP passcode refused");
                continue;
            }
            let res = &share["result"];
            let confirm = res["dev_confirm"].as_str().and_then(|s| B64.decode(s).ok());
            if confirm.as_deref() != Some(keys.dev_confirm.as_slice()) {
                return Err(TapoError::Protocol(
                    "the camera's SPAKE2+ confirmation does not match; not the camera we expect"
                        .into(),
                ));
            }
            st.tpap_passcode = Some(i);
            return Ok(Session {
                kind: LoginKind::Tpap,
                stok: Self::stok(res)?,
                seq: start_seq(res),
                secure: None,
                tpap: Some(keys.session),
            });
        }
        Err(TapoError::BadPassword)
    }

    fn stok(res: &Value) -> Result<String, TapoError> {
        res["stok"]
            .as_str()
            .filter(|s| !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric()))
            .map(str::to_string)
            .ok_or_else(|| TapoError::Protocol("login answer without a usable stok".into()))
    }

    fn owner(res: &Value) -> Result<(), TapoError> {
        match res["user_group"].as_str() {
            None | Some("root") => Ok(()),
            Some(g) => Err(TapoError::NotOwner(g.to_string())),
        }
    }

    fn refusal(v: &Value, user: &str) -> TapoError {
        let inner = v["result"]["data"]["code"].as_i64();
        match (code(v), inner) {
            (_, Some(-40411)) | (_, Some(-60502)) => TapoError::BadUsername(user.to_string()),
            (-40211, _) => TapoError::ThirdPartyOff,
            (-40401 | -40413 | -40209 | -40418 | -40420, _) => TapoError::BadPassword,
            (c, _) => TapoError::Device {
                method: "login".into(),
                code: c,
                msg: v["msg"].as_str().map(str::to_string),
            },
        }
    }
}
