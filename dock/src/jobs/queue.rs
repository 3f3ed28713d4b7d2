//! The job queue's state transitions in SQL. Every transition that depends on the lease checks
//! the holder in its `WHERE` clause, so a worker whose lease was taken over changes nothing.

use rusqlite::{Connection, OptionalExtension, Transaction};

use crate::db::DbError;

/// How the queue retries: attempts before `dead`, exponential backoff between them.
#[derive(Debug, Clone, Copy)]
pub struct RetryPolicy {
    pub max_attempts: u32,
    pub base_delay_ms: i64,
    pub max_delay_ms: i64,
}

impl Default for RetryPolicy {
    fn default() -> Self {
        Self {
            max_attempts: 5,
            base_delay_ms: 1_000,
            max_delay_ms: 5 * 60_000,
        }
    }
}

impl RetryPolicy {
    /// Delay before the attempt after `attempts` failed ones: base · 2^(attempts − 1), capped.
    pub fn delay_ms(&self, attempts: u32) -> i64 {
        let shift = attempts.saturating_sub(1).min(40);
        self.base_delay_ms
            .saturating_mul(1_i64 << shift)
            .min(self.max_delay_ms)
    }
}

/// A job a worker holds the lease of.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Claimed {
    pub id: i64,
    pub kind: String,
    pub payload: String,
    /// 1 for the first attempt.
    pub attempt: u32,
    pub lease_holder: String,
}

/// Queues a job inside the caller's transaction. With a `unique_key`, queuing the same work twice
/// (a retried completion, a re-run ingestion) keeps the first job; returns whether one was added.
pub fn enqueue(
    tx: &Transaction<'_>,
    kind: &str,
    payload: &str,
    unique_key: Option<&str>,
    max_attempts: u32,
    now_ms: i64,
) -> Result<bool, DbError> {
    let n = tx.execute(
        "INSERT INTO jobs (kind, payload, unique_key, state, max_attempts, run_after_ms, created_ms)
         VALUES (?1, ?2, ?3, 'pending', ?4, ?5, ?5)
         ON CONFLICT (unique_key) DO NOTHING",
        (kind, payload, unique_key, max_attempts, now_ms),
    )?;
    Ok(n == 1)
}

/// Claims the oldest due job of one of `kinds`: a pending one whose backoff has passed, or a
/// running one whose lease expired (its worker died). A job whose lease expired on its last
/// attempt goes `dead` instead.
pub fn claim(
    conn: &mut Connection,
    kinds: &[&str],
    holder: &str,
    lease_ms: i64,
    now_ms: i64,
) -> Result<Option<Claimed>, DbError> {
    if kinds.is_empty() {
        return Ok(None);
    }
    let tx = conn.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
    tx.execute(
        "UPDATE jobs SET state = 'dead', lease_holder = NULL, lease_expires_ms = NULL,
                last_error = COALESCE(last_error, 'lease expired') || ' (lease expired on the last attempt)',
                finished_ms = ?1
         WHERE state = 'running' AND lease_expires_ms < ?1 AND attempts >= max_attempts",
        [now_ms],
    )?;
    let placeholders = vec!["?"; kinds.len()].join(", ");
    let sql = format!(
        "SELECT id FROM jobs
         WHERE kind IN ({placeholders})
           AND ((state = 'pending' AND run_after_ms <= ?{n}) OR (state = 'running' AND lease_expires_ms < ?{n}))
         ORDER BY run_after_ms, id LIMIT 1",
        n = kinds.len() + 1
    );
    let mut params: Vec<&dyn rusqlite::ToSql> =
        kinds.iter().map(|k| k as &dyn rusqlite::ToSql).collect();
    params.push(&now_ms);
    let id: Option<i64> = tx
        .query_row(&sql, params.as_slice(), |r| r.get(0))
        .optional()?;
    let Some(id) = id else {
        tx.commit()?;
        return Ok(None);
    };
    let claimed = tx.query_row(
        "UPDATE jobs SET state = 'running', attempts = attempts + 1, lease_holder = ?2,
                lease_expires_ms = ?3
         WHERE id = ?1
         RETURNING id, kind, payload, attempts",
        (id, holder, now_ms + lease_ms),
        |r| {
            Ok(Claimed {
                id: r.get(0)?,
                kind: r.get(1)?,
                payload: r.get(2)?,
                attempt: r.get(3)?,
                lease_holder: holder.to_string(),
            })
        },
    )?;
    tx.commit()?;
    Ok(Some(claimed))
}

/// Extends the lease; false when the lease is no longer ours (expired and claimed by another).
pub fn heartbeat(
    conn: &Connection,
    id: i64,
    holder: &str,
    lease_ms: i64,
    now_ms: i64,
) -> Result<bool, DbError> {
    let n = conn.execute(
        "UPDATE jobs SET lease_expires_ms = ?3
         WHERE id = ?1 AND state = 'running' AND lease_holder = ?2",
        (id, holder, now_ms + lease_ms),
    )?;
    Ok(n == 1)
}

/// Completes a job and writes its results in one transaction, only while `holder` still holds a
/// live lease; returns false (and writes nothing) otherwise.
pub fn complete(
    conn: &mut Connection,
    id: i64,
    holder: &str,
    now_ms: i64,
    write_results: impl FnOnce(&Transaction<'_>) -> Result<(), DbError>,
) -> Result<bool, DbError> {
    let tx = conn.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
    let n = tx.execute(
        "UPDATE jobs SET state = 'done', lease_holder = NULL, lease_expires_ms = NULL,
                finished_ms = ?3
         WHERE id = ?1 AND state = 'running' AND lease_holder = ?2 AND lease_expires_ms >= ?3",
        (id, holder, now_ms),
    )?;
    if n != 1 {
        return Ok(false);
    }
    write_results(&tx)?;
    tx.commit()?;
    Ok(true)
}

/// Records a failed attempt: back to `pending` after the policy's backoff, or `dead` once the
/// attempts are used up. False when the lease is no longer ours.
pub fn fail(
    conn: &Connection,
    id: i64,
    holder: &str,
    error: &str,
    policy: &RetryPolicy,
    now_ms: i64,
) -> Result<bool, DbError> {
    let attempts: Option<(u32, u32)> = conn
        .query_row(
            "SELECT attempts, max_attempts FROM jobs
             WHERE id = ?1 AND state = 'running' AND lease_holder = ?2",
            (id, holder),
            |r| Ok((r.get(0)?, r.get(1)?)),
        )
        .optional()?;
    let Some((attempts, max_attempts)) = attempts else {
        return Ok(false);
    };
    let n = if attempts >= max_attempts {
        conn.execute(
            "UPDATE jobs SET state = 'dead', lease_holder = NULL, lease_expires_ms = NULL,
                    last_error = ?3, finished_ms = ?4
             WHERE id = ?1 AND state = 'running' AND lease_holder = ?2",
            (id, holder, error, now_ms),
        )?
    } else {
        conn.execute(
            "UPDATE jobs SET state = 'pending', lease_holder = NULL, lease_expires_ms = NULL,
                    last_error = ?3, run_after_ms = ?4
             WHERE id = ?1 AND state = 'running' AND lease_holder = ?2",
            (id, holder, error, now_ms + policy.delay_ms(attempts)),
        )?
    };
    Ok(n == 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn queue() -> (tempfile::TempDir, Connection) {
        let dir = tempfile::tempdir().unwrap();
        let conn = crate::db::open(&dir.path().join("q.sqlite")).unwrap();
        conn.execute_batch("CREATE TABLE results (key TEXT PRIMARY KEY, n INTEGER NOT NULL)")
            .unwrap();
        (dir, conn)
    }

    fn add(conn: &mut Connection, key: Option<&str>, max_attempts: u32) -> bool {
        let tx = conn.transaction().unwrap();
        let added = enqueue(&tx, "k", "{}", key, max_attempts, 0).unwrap();
        tx.commit().unwrap();
        added
    }

    fn state(conn: &Connection, id: i64) -> (String, u32) {
        conn.query_row(
            "SELECT state, attempts FROM jobs WHERE id = ?1",
            [id],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )
        .unwrap()
    }

    #[test]
    fn a_unique_key_queues_the_work_once() {
        let (_d, mut c) = queue();
        assert!(add(&mut c, Some("a"), 3));
        assert!(!add(&mut c, Some("a"), 3));
        assert!(add(&mut c, None, 3));
        assert!(add(&mut c, None, 3));
        let n: i64 = c
            .query_row("SELECT COUNT(*) FROM jobs", [], |r| r.get(0))
            .unwrap();
        assert_eq!(n, 3);
    }

    #[test]
    fn an_expired_lease_lets_another_worker_claim_and_heartbeats_keep_it() {
        let (_d, mut c) = queue();
        add(&mut c, None, 5);
        let a = claim(&mut c, &["k"], "A", 100, 0).unwrap().unwrap();
        assert_eq!(a.attempt, 1);
        assert_eq!(claim(&mut c, &["k"], "B", 100, 50).unwrap(), None);
        assert!(heartbeat(&c, a.id, "A", 100, 90).unwrap());
        assert_eq!(
            claim(&mut c, &["k"], "B", 100, 150).unwrap(),
            None,
            "heartbeat extended to 190"
        );
        let b = claim(&mut c, &["k"], "B", 100, 191).unwrap().unwrap();
        assert_eq!((b.id, b.attempt), (a.id, 2));
        assert!(
            !heartbeat(&c, a.id, "A", 100, 200).unwrap(),
            "A lost its lease"
        );
        assert_eq!(claim(&mut c, &["other"], "C", 100, 10_000).unwrap(), None);
    }

    #[test]
    fn a_stale_worker_cannot_complete_or_fail_and_writes_nothing() {
        let (_d, mut c) = queue();
        add(&mut c, None, 5);
        let a = claim(&mut c, &["k"], "A", 100, 0).unwrap().unwrap();
        let b = claim(&mut c, &["k"], "B", 100, 101).unwrap().unwrap();
        let write = |tx: &Transaction<'_>| {
            tx.execute(
                "INSERT INTO results VALUES ('x', 1) ON CONFLICT (key) DO UPDATE SET n = n + 1",
                [],
            )?;
            Ok(())
        };
        assert!(!complete(&mut c, a.id, "A", 150, write).unwrap());
        assert!(!fail(&c, a.id, "A", "late", &RetryPolicy::default(), 150).unwrap());
        let n: i64 = c
            .query_row("SELECT COUNT(*) FROM results", [], |r| r.get(0))
            .unwrap();
        assert_eq!(n, 0);
        assert!(complete(&mut c, b.id, "B", 150, write).unwrap());
        assert_eq!(state(&c, b.id), ("done".into(), 2));
        let n: i64 = c
            .query_row("SELECT n FROM results", [], |r| r.get(0))
            .unwrap();
        assert_eq!(n, 1);
        // A holder whose lease lapsed (even unclaimed) cannot complete either.
        add(&mut c, None, 5);
        let d = claim(&mut c, &["k"], "D", 100, 1000).unwrap().unwrap();
        assert!(!complete(&mut c, d.id, "D", 1101, |_| Ok(())).unwrap());
    }

    #[test]
    fn failures_back_off_exponentially_then_go_dead() {
        let p = RetryPolicy {
            max_attempts: 3,
            base_delay_ms: 100,
            max_delay_ms: 150,
        };
        assert_eq!(
            (p.delay_ms(1), p.delay_ms(2), p.delay_ms(3)),
            (100, 150, 150)
        );
        let unbounded = RetryPolicy {
            max_delay_ms: i64::MAX,
            ..p
        };
        assert_eq!(unbounded.delay_ms(4), 800);
        let (_d, mut c) = queue();
        add(&mut c, None, 3);
        let j = claim(&mut c, &["k"], "A", 1000, 0).unwrap().unwrap();
        assert!(fail(&c, j.id, "A", "boom 1", &p, 10).unwrap());
        assert_eq!(state(&c, j.id), ("pending".into(), 1));
        assert_eq!(
            claim(&mut c, &["k"], "A", 1000, 109).unwrap(),
            None,
            "backing off"
        );
        let j = claim(&mut c, &["k"], "A", 1000, 110).unwrap().unwrap();
        assert!(fail(&c, j.id, "A", "boom 2", &p, 120).unwrap());
        assert_eq!(claim(&mut c, &["k"], "A", 1000, 269).unwrap(), None);
        let j = claim(&mut c, &["k"], "A", 1000, 270).unwrap().unwrap();
        assert_eq!(j.attempt, 3);
        assert!(fail(&c, j.id, "A", "boom 3", &p, 300).unwrap());
        assert_eq!(state(&c, j.id), ("dead".into(), 3));
        let err: String = c
            .query_row("SELECT last_error FROM jobs WHERE id = ?1", [j.id], |r| {
                r.get(0)
            })
            .unwrap();
        assert_eq!(err, "boom 3");
        assert_eq!(claim(&mut c, &["k"], "A", 1000, 1_000_000).unwrap(), None);
    }

    #[test]
    fn a_lease_expiring_on_the_last_attempt_is_dead() {
        let (_d, mut c) = queue();
        add(&mut c, None, 1);
        let j = claim(&mut c, &["k"], "A", 100, 0).unwrap().unwrap();
        assert_eq!(claim(&mut c, &["k"], "B", 100, 500).unwrap(), None);
        assert_eq!(state(&c, j.id), ("dead".into(), 1));
    }
}
