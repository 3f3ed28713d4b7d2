//! Per-robot bearer tokens. The dock keeps only each token's SHA-256 and compares digests in
//! constant time, so neither a stolen database nor response timing reveals a token.

use std::io::Read;

use rusqlite::{Connection, OptionalExtension};
use serde::Serialize;
use sha2::{Digest, Sha256};

use crate::db::{self, DbError};

/// Errors of robot registration.
#[derive(Debug, thiserror::Error)]
pub enum AuthError {
    #[error("invalid robot name {0:?}: use 1-64 of A-Z a-z 0-9 _ . - (not starting with '.')")]
    BadName(String),
    #[error("robot {0:?} already exists")]
    Exists(String),
    #[error("no randomness: {0}")]
    Random(#[from] std::io::Error),
    #[error(transparent)]
    Db(#[from] DbError),
}

impl From<rusqlite::Error> for AuthError {
    fn from(e: rusqlite::Error) -> Self {
        Self::Db(e.into())
    }
}

/// An authenticated robot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Robot {
    pub id: i64,
    pub name: String,
}

/// A robot as listed (never with its token).
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct RobotInfo {
    pub id: i64,
    pub name: String,
    pub created_ms: i64,
}

/// `n` bytes from the kernel's CSPRNG, as lowercase hex.
pub fn random_hex(n: usize) -> std::io::Result<String> {
    let mut buf = vec![0u8; n];
    std::fs::File::open("/dev/urandom")?.read_exact(&mut buf)?;
    Ok(shared::upload::to_hex(&buf))
}

fn token_digest(token: &str) -> [u8; 32] {
    Sha256::digest(token.as_bytes()).into()
}

/// Equality whose time does not depend on where the inputs differ.
pub fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    let diff = a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y));
    std::hint::black_box(diff) == 0
}

/// Registers a robot and returns its new token (shown once: only its digest is stored).
pub fn add_robot(conn: &Connection, name: &str) -> Result<String, AuthError> {
    if !shared::upload::valid_name(name) {
        return Err(AuthError::BadName(name.to_string()));
    }
    let exists: Option<i64> = conn
        .query_row("SELECT id FROM robots WHERE name = ?1", [name], |r| {
            r.get(0)
        })
        .optional()?;
    if exists.is_some() {
        return Err(AuthError::Exists(name.to_string()));
    }
    let token = format!("dk1_{}", random_hex(32)?);
    conn.execute(
        "INSERT INTO robots (name, token_sha256, created_ms) VALUES (?1, ?2, ?3)",
        (name, token_digest(&token).as_slice(), db::now_ms()),
    )?;
    Ok(token)
}

pub fn list_robots(conn: &Connection) -> Result<Vec<RobotInfo>, DbError> {
    let mut st = conn.prepare("SELECT id, name, created_ms FROM robots ORDER BY name")?;
    let rows = st.query_map([], |r| {
        Ok(RobotInfo {
            id: r.get(0)?,
            name: r.get(1)?,
            created_ms: r.get(2)?,
        })
    })?;
    Ok(rows.collect::<Result<_, _>>()?)
}

/// The robot whose token this is. Every stored digest is compared (in constant time), so the
/// answer's timing does not depend on which robot, if any, matched.
pub fn authenticate(conn: &Connection, token: &str) -> Result<Option<Robot>, DbError> {
    let digest = token_digest(token);
    let mut st = conn.prepare_cached("SELECT id, name, token_sha256 FROM robots")?;
    let mut rows = st.query([])?;
    let mut found = None;
    while let Some(r) = rows.next()? {
        let stored: Vec<u8> = r.get(2)?;
        if constant_time_eq(&stored, &digest) {
            found = Some(Robot {
                id: r.get(0)?,
                name: r.get(1)?,
            });
        }
    }
    Ok(found)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_token_authenticates_its_robot_only_and_is_not_stored() {
        let dir = tempfile::tempdir().unwrap();
        let conn = db::open(&dir.path().join("d.sqlite")).unwrap();
        let a = add_robot(&conn, "r1").unwrap();
        let b = add_robot(&conn, "r2").unwrap();
        assert_ne!(a, b);
        assert_eq!(authenticate(&conn, &a).unwrap().unwrap().name, "r1");
        assert_eq!(authenticate(&conn, &b).unwrap().unwrap().name, "r2");
        assert_eq!(authenticate(&conn, "dk1_nope").unwrap(), None);
        let stored: Vec<u8> = conn
            .query_row("SELECT token_sha256 FROM robots WHERE name='r1'", [], |r| {
                r.get(0)
            })
            .unwrap();
        assert_ne!(stored, a.as_bytes());
        assert!(matches!(add_robot(&conn, "r1"), Err(AuthError::Exists(_))));
        assert!(matches!(
            add_robot(&conn, "../x"),
            Err(AuthError::BadName(_))
        ));
        assert_eq!(list_robots(&conn).unwrap().len(), 2);
    }

    #[test]
    fn constant_time_eq_compares_whole_inputs() {
        assert!(constant_time_eq(b"abc", b"abc"));
        assert!(!constant_time_eq(b"abc", b"abd"));
        assert!(!constant_time_eq(b"abc", b"ab"));
    }
}
