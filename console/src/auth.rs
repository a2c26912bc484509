//! Operator access: Argon2 password check, login sessions (cookie + CSRF token), failed-login
//! lockout and a per-session command rate limit.
//!
//! A session is a random 256-bit token in an `HttpOnly; SameSite=Strict` cookie. Every
//! request that changes anything must also carry the session's CSRF token in the
//! `X-CSRF-Token` header (a second random value the page got at login and that another
//! site cannot read), so a forged cross-site form post fails even if a browser sent the
//! cookie.

use std::collections::HashMap;
use std::net::IpAddr;

use argon2::Argon2;
use argon2::password_hash::rand_core::{OsRng, RngCore};
use argon2::password_hash::{PasswordHash, PasswordHasher, PasswordVerifier, SaltString};

use crate::config::AuthConfig;

/// Name of the session cookie.
pub const SESSION_COOKIE: &str = "meshslam_session";
/// Header that carries the CSRF token.
pub const CSRF_HEADER: &str = "x-csrf-token";

/// Upper bound on live sessions (oldest idle ones are evicted first).
const MAX_SESSIONS: usize = 256;
/// Upper bound on addresses tracked for failed logins.
const MAX_TRACKED_ADDRESSES: usize = 4096;
const FAILURE_WINDOW_NS: u64 = 60_000_000_000;

/// Checks that `hash` is an Argon2 PHC string; the reason when it is not.
pub fn check_password_hash(hash: &str) -> Result<(), String> {
    let parsed = PasswordHash::new(hash).map_err(|err| {
        format!("not a PHC password hash ({err}); make one with `meshslam-console hash-password`")
    })?;
    if !parsed.algorithm.as_str().starts_with("argon2") {
        return Err(format!(
            "algorithm {} is not Argon2; make one with `meshslam-console hash-password`",
            parsed.algorithm
        ));
    }
    Ok(())
}

/// Hashes `password` with Argon2id and a random salt (for `hash-password` and tests).
pub fn hash_password(password: &str) -> Result<String, String> {
    let salt = SaltString::generate(&mut OsRng);
    Argon2::default()
        .hash_password(password.as_bytes(), &salt)
        .map(|h| h.to_string())
        .map_err(|err| format!("cannot hash the password: {err}"))
}

fn random_token() -> String {
    let mut bytes = [0u8; 32];
    OsRng.fill_bytes(&mut bytes);
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Compares two strings in time independent of where they differ.
fn constant_time_eq(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// A logged-in operator.
#[derive(Debug, Clone)]
pub struct Session {
    pub operator: String,
    pub csrf_token: String,
    last_used_ns: u64,
    /// Command token bucket: tokens available and when it was last refilled.
    tokens: f64,
    refilled_ns: u64,
}

/// Why a login was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LoginError {
    #[error("wrong operator or password")]
    WrongCredentials,
    #[error("too many failed logins from this address; try again in {retry_after_s} s")]
    LockedOut { retry_after_s: u64 },
    #[error("no operator password is configured (auth.password_hash): this console only watches")]
    NoPasswordConfigured,
}

/// Why a request is not allowed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum AccessError {
    #[error("login required")]
    NotLoggedIn,
    #[error("missing or wrong CSRF token")]
    BadCsrf,
    #[error("too many commands; slow down")]
    RateLimited,
}

#[derive(Debug, Default, Clone, Copy)]
struct Failures {
    count: u32,
    window_start_ns: u64,
    locked_until_ns: u64,
}

/// Sessions and login throttling of one console.
#[derive(Debug)]
pub struct Auth {
    config: AuthConfig,
    max_commands_per_s: f64,
    sessions: HashMap<String, Session>,
    failures: HashMap<IpAddr, Failures>,
}

impl Auth {
    pub fn new(config: AuthConfig, max_commands_per_s: u32) -> Self {
        Self {
            config,
            max_commands_per_s: f64::from(max_commands_per_s),
            sessions: HashMap::new(),
            failures: HashMap::new(),
        }
    }

    /// Whether watching needs a login.
    pub fn read_only_view(&self) -> bool {
        self.config.read_only_view
    }

    /// Checks the credentials; on success returns the new session's (token, session).
    pub fn login(
        &mut self,
        from: IpAddr,
        operator: &str,
        password: &str,
        now_ns: u64,
    ) -> Result<(String, Session), LoginError> {
        if self.config.password_hash.is_empty() {
            return Err(LoginError::NoPasswordConfigured);
        }
        let entry = self.failures.get(&from).copied().unwrap_or_default();
        if entry.locked_until_ns > now_ns {
            return Err(LoginError::LockedOut {
                retry_after_s: (entry.locked_until_ns - now_ns).div_ceil(1_000_000_000),
            });
        }
        let password_ok = PasswordHash::new(&self.config.password_hash).is_ok_and(|hash| {
            Argon2::default()
                .verify_password(password.as_bytes(), &hash)
                .is_ok()
        });
        let operator_ok = constant_time_eq(operator, &self.config.operator);
        if !(password_ok && operator_ok) {
            self.record_failure(from, now_ns);
            return Err(LoginError::WrongCredentials);
        }
        self.failures.remove(&from);
        self.evict(now_ns);
        let token = random_token();
        let session = Session {
            operator: operator.to_owned(),
            csrf_token: random_token(),
            last_used_ns: now_ns,
            tokens: self.max_commands_per_s,
            refilled_ns: now_ns,
        };
        self.sessions.insert(token.clone(), session.clone());
        Ok((token, session))
    }

    fn record_failure(&mut self, from: IpAddr, now_ns: u64) {
        if self.failures.len() >= MAX_TRACKED_ADDRESSES && !self.failures.contains_key(&from) {
            // Forget addresses whose window and lockout are over; if all are live, the
            // oldest window goes (bounded memory under a spray of source addresses).
            self.failures.retain(|_, f| {
                f.locked_until_ns > now_ns
                    || now_ns.saturating_sub(f.window_start_ns) < FAILURE_WINDOW_NS
            });
            if self.failures.len() >= MAX_TRACKED_ADDRESSES
                && let Some(oldest) = self
                    .failures
                    .iter()
                    .min_by_key(|(_, f)| f.window_start_ns)
                    .map(|(ip, _)| *ip)
            {
                self.failures.remove(&oldest);
            }
        }
        let f = self.failures.entry(from).or_default();
        if now_ns.saturating_sub(f.window_start_ns) >= FAILURE_WINDOW_NS {
            f.count = 0;
            f.window_start_ns = now_ns;
        }
        f.count += 1;
        if f.count >= self.config.max_failed_logins {
            f.locked_until_ns = now_ns + self.config.lockout_s * 1_000_000_000;
            f.count = 0;
        }
    }

    fn evict(&mut self, now_ns: u64) {
        let idle_ns = self.config.session_idle_s * 1_000_000_000;
        self.sessions
            .retain(|_, s| now_ns.saturating_sub(s.last_used_ns) < idle_ns);
        while self.sessions.len() >= MAX_SESSIONS {
            let Some(oldest) = self
                .sessions
                .iter()
                .min_by_key(|(_, s)| s.last_used_ns)
                .map(|(t, _)| t.clone())
            else {
                break;
            };
            self.sessions.remove(&oldest);
        }
    }

    /// The live session of `token`, touched.
    pub fn session(&mut self, token: Option<&str>, now_ns: u64) -> Result<&Session, AccessError> {
        let idle_ns = self.config.session_idle_s * 1_000_000_000;
        let token = token.ok_or(AccessError::NotLoggedIn)?;
        let expired = match self.sessions.get(token) {
            None => return Err(AccessError::NotLoggedIn),
            Some(s) => now_ns.saturating_sub(s.last_used_ns) >= idle_ns,
        };
        if expired {
            self.sessions.remove(token);
            return Err(AccessError::NotLoggedIn);
        }
        let s = self
            .sessions
            .get_mut(token)
            .ok_or(AccessError::NotLoggedIn)?;
        s.last_used_ns = now_ns;
        Ok(s)
    }

    /// Authorises one command: a live session, the right CSRF token and a token from the
    /// session's bucket.
    pub fn authorize_command(
        &mut self,
        token: Option<&str>,
        csrf: Option<&str>,
        now_ns: u64,
    ) -> Result<String, AccessError> {
        let rate = self.max_commands_per_s;
        self.session(token, now_ns)?;
        let s = token
            .and_then(|t| self.sessions.get_mut(t))
            .ok_or(AccessError::NotLoggedIn)?;
        if !csrf.is_some_and(|c| constant_time_eq(c, &s.csrf_token)) {
            return Err(AccessError::BadCsrf);
        }
        let elapsed_s = now_ns.saturating_sub(s.refilled_ns) as f64 * 1e-9;
        s.tokens = (s.tokens + elapsed_s * rate).min(rate);
        s.refilled_ns = now_ns;
        if s.tokens < 1.0 {
            return Err(AccessError::RateLimited);
        }
        s.tokens -= 1.0;
        Ok(s.operator.clone())
    }

    /// Ends the session of `token` (logout).
    pub fn logout(&mut self, token: &str) {
        self.sessions.remove(token);
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    const SEC: u64 = 1_000_000_000;

    fn auth() -> Auth {
        let config = AuthConfig {
            password_hash: hash_password("correct horse").unwrap(),
            ..AuthConfig::default()
        };
        Auth::new(config, 5)
    }

    fn ip(last: u8) -> IpAddr {
        IpAddr::from([10, 0, 0, last])
    }

    #[test]
    fn hash_is_argon2id_and_checks() {
        let hash = hash_password("x").unwrap();
        assert!(hash.starts_with("$argon2id$"), "{hash}");
        check_password_hash(&hash).unwrap();
        assert!(check_password_hash("plain text").is_err());
    }

    #[test]
    fn right_password_logs_in_wrong_one_does_not() {
        let mut a = auth();
        assert_eq!(
            a.login(ip(1), "operator", "wrong", 0).unwrap_err(),
            LoginError::WrongCredentials
        );
        assert_eq!(
            a.login(ip(1), "intruder", "correct horse", 0).unwrap_err(),
            LoginError::WrongCredentials
        );
        let (token, s) = a.login(ip(1), "operator", "correct horse", 0).unwrap();
        assert_eq!(token.len(), 64);
        assert_ne!(token, s.csrf_token);
        assert!(a.session(Some(&token), SEC).is_ok());
        assert_eq!(
            a.session(Some("forged"), SEC).unwrap_err(),
            AccessError::NotLoggedIn
        );
    }

    #[test]
    fn repeated_failures_lock_the_address_out_even_for_the_right_password() {
        let mut a = auth();
        for i in 0..5 {
            assert!(a.login(ip(2), "operator", "guess", i * SEC).is_err());
        }
        let err = a
            .login(ip(2), "operator", "correct horse", 6 * SEC)
            .unwrap_err();
        assert!(matches!(err, LoginError::LockedOut { .. }), "{err:?}");
        // Another address is not affected; after the lockout the right password works.
        assert!(a.login(ip(3), "operator", "correct horse", 6 * SEC).is_ok());
        assert!(
            a.login(ip(2), "operator", "correct horse", 70 * SEC)
                .is_ok()
        );
    }

    #[test]
    fn commands_need_csrf_and_are_rate_limited() {
        let mut a = auth();
        let (token, s) = a.login(ip(1), "operator", "correct horse", 0).unwrap();
        assert_eq!(
            a.authorize_command(Some(&token), None, 0).unwrap_err(),
            AccessError::BadCsrf
        );
        assert_eq!(
            a.authorize_command(None, Some(&s.csrf_token), 0)
                .unwrap_err(),
            AccessError::NotLoggedIn
        );
        for _ in 0..5 {
            a.authorize_command(Some(&token), Some(&s.csrf_token), 0)
                .unwrap();
        }
        assert_eq!(
            a.authorize_command(Some(&token), Some(&s.csrf_token), 0)
                .unwrap_err(),
            AccessError::RateLimited
        );
        // A second later the bucket has refilled.
        a.authorize_command(Some(&token), Some(&s.csrf_token), SEC)
            .unwrap();
    }

    #[test]
    fn idle_sessions_expire_and_logout_ends_one() {
        let mut a = auth();
        let (t1, _) = a.login(ip(1), "operator", "correct horse", 0).unwrap();
        let idle = AuthConfig::default().session_idle_s * SEC;
        assert_eq!(
            a.session(Some(&t1), idle + 1).unwrap_err(),
            AccessError::NotLoggedIn
        );
        let (t2, _) = a.login(ip(1), "operator", "correct horse", 0).unwrap();
        a.logout(&t2);
        assert_eq!(
            a.session(Some(&t2), 1).unwrap_err(),
            AccessError::NotLoggedIn
        );
    }
}
