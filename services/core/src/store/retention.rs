//! What the retention keeps: pins, the ended jobs past it, their deletion, an owner's store use.

use super::sql::args;
use super::{Store, StoreError};

impl Store {
    /// Pin (or unpin) job `id`'s result: a pinned job is never deleted for its age or its owner's
    /// store use.
    pub fn pin(&self, id: &str, pinned: bool) -> Result<(), StoreError> {
        self.session(|s| s.execute("UPDATE jobs SET pinned = ?2 WHERE id = ?1", args![id, pinned]))?;
        Ok(())
    }

    /// The ended, unpinned jobs to delete: those that ended before `ended_before_ms`, then, per
    /// owner over their `max_bytes(owner)`, their oldest until the rest fits; at most `count`.
    pub fn expired(
        &self,
        ended_before_ms: u64,
        max_bytes: impl Fn(&str) -> u64,
        count: usize,
    ) -> Result<Vec<String>, StoreError> {
        let (expired, sizes) = self.session(|s| {
            let expired = s.query(
                "SELECT id FROM jobs WHERE ended_ms IS NOT NULL AND ended_ms < ?1 AND pinned = 0 ORDER BY ended_ms, seq LIMIT ?2",
                args![ended_before_ms, count],
            )?;
            // Each owner's ended jobs, newest first, with the bytes they keep.
            let sizes = s.query(
                "SELECT j.owner, j.id, j.pinned,
                        COALESCE((SELECT SUM(LENGTH(b.data)) FROM batches b WHERE b.job = j.id), 0)
                      + COALESCE((SELECT LENGTH(r.data) FROM results r WHERE r.hash = j.result_hash), 0)
                 FROM jobs j WHERE j.ended_ms IS NOT NULL ORDER BY j.owner, j.ended_ms DESC, j.seq DESC",
                &[],
            )?;
            Ok((expired, sizes))
        })?;
        let mut doomed: Vec<String> = expired.iter().map(|r| r.get(0)).collect::<Result<_, _>>()?;
        let (mut owner, mut kept, mut limit) = (String::new(), 0u64, u64::MAX);
        for row in sizes {
            let (job_owner, id, pinned, bytes): (String, String, bool, u64) =
                (row.get(0)?, row.get(1)?, row.get(2)?, row.get(3)?);
            if job_owner != owner {
                limit = max_bytes(&job_owner);
                (owner, kept) = (job_owner, 0);
            }
            kept += bytes;
            if kept > limit && !pinned && doomed.len() < count && !doomed.contains(&id) {
                doomed.push(id);
            }
        }
        Ok(doomed)
    }

    /// Delete job `id` with its transitions, batches and (if no other job shares it) result, a
    /// few batches per transaction so that running jobs' writes never wait long.
    pub fn delete(&self, id: &str) -> Result<(), StoreError> {
        loop {
            let deleted = self.session(|s| {
                s.execute(
                    "DELETE FROM batches WHERE job = ?1 AND seq IN (SELECT seq FROM batches WHERE job = ?1 ORDER BY seq LIMIT 256)",
                    args![id],
                )
            })?;
            if deleted == 0 {
                break;
            }
        }
        self.transaction(|tx| {
            let hash = tx.query_opt("SELECT result_hash FROM jobs WHERE id = ?1", args![id])?;
            tx.execute("DELETE FROM transitions WHERE job = ?1", args![id])?;
            tx.execute("DELETE FROM jobs WHERE id = ?1", args![id])?;
            if let Some(hash) = hash.map(|row| row.get::<Option<String>>(0)).transpose()?.flatten() {
                tx.execute(
                    "DELETE FROM results WHERE hash = ?1 AND NOT EXISTS (SELECT 1 FROM jobs WHERE result_hash = ?1)",
                    args![&hash],
                )?;
            }
            Ok(())
        })
    }

    /// Bytes of spike batches and results the jobs of `owner` keep in the store.
    pub fn bytes_of(&self, owner: &str) -> Result<u64, StoreError> {
        let row = self.session(|s| {
            s.query_one(
                "SELECT COALESCE((SELECT SUM(LENGTH(b.data)) FROM batches b JOIN jobs j ON j.id = b.job WHERE j.owner = ?1), 0)
                      + COALESCE((SELECT SUM(LENGTH(r.data)) FROM results r
                                  WHERE r.hash IN (SELECT result_hash FROM jobs WHERE owner = ?1)), 0)",
                args![owner],
            )
        })?;
        row.get(0)
    }
}
