//! What the retention keeps: pins, the ended jobs past it, their deletion, an owner's store use.

use super::{Store, StoreError};
use rusqlite::{params, OptionalExtension};

impl Store {
    /// Pin (or unpin) job `id`'s result: a pinned job is never deleted for its age or its owner's
    /// store use.
    pub fn pin(&self, id: &str, pinned: bool) -> Result<(), StoreError> {
        self.db().execute("UPDATE jobs SET pinned = ?2 WHERE id = ?1", params![id, pinned])?;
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
        let db = self.db();
        let mut doomed: Vec<String> = {
            let mut q = db.prepare(
                "SELECT id FROM jobs WHERE ended_ms IS NOT NULL AND ended_ms < ?1 AND pinned = 0 ORDER BY ended_ms, seq LIMIT ?2",
            )?;
            let rows = q.query_map(params![ended_before_ms as i64, count as i64], |r| r.get(0))?;
            rows.collect::<Result<_, _>>()?
        };
        // Each owner's ended jobs, newest first, with the bytes they keep.
        let mut q = db.prepare(
            "SELECT j.owner, j.id, j.pinned,
                    COALESCE((SELECT SUM(LENGTH(b.data)) FROM batches b WHERE b.job = j.id), 0)
                  + COALESCE((SELECT LENGTH(r.data) FROM results r WHERE r.hash = j.result_hash), 0)
             FROM jobs j WHERE j.ended_ms IS NOT NULL ORDER BY j.owner, j.ended_ms DESC, j.seq DESC",
        )?;
        let rows = q.query_map([], |r| {
            Ok((r.get::<_, String>(0)?, r.get::<_, String>(1)?, r.get::<_, bool>(2)?, r.get::<_, i64>(3)?))
        })?;
        let (mut owner, mut kept, mut limit) = (String::new(), 0u64, u64::MAX);
        for row in rows {
            let (job_owner, id, pinned, bytes) = row?;
            if job_owner != owner {
                limit = max_bytes(&job_owner);
                (owner, kept) = (job_owner, 0);
            }
            kept += bytes as u64;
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
            let deleted = self.db().execute(
                "DELETE FROM batches WHERE rowid IN (SELECT rowid FROM batches WHERE job = ?1 LIMIT 256)",
                params![id],
            )?;
            if deleted == 0 {
                break;
            }
        }
        let mut db = self.db();
        let tx = db.transaction()?;
        let hash: Option<Option<String>> =
            tx.query_row("SELECT result_hash FROM jobs WHERE id = ?1", params![id], |r| r.get(0)).optional()?;
        tx.execute("DELETE FROM transitions WHERE job = ?1", params![id])?;
        tx.execute("DELETE FROM jobs WHERE id = ?1", params![id])?;
        if let Some(Some(hash)) = hash {
            tx.execute(
                "DELETE FROM results WHERE hash = ?1 AND NOT EXISTS (SELECT 1 FROM jobs WHERE result_hash = ?1)",
                params![hash],
            )?;
        }
        tx.commit()?;
        Ok(())
    }

    /// Bytes of spike batches and results the jobs of `owner` keep in the store.
    pub fn bytes_of(&self, owner: &str) -> Result<u64, StoreError> {
        let bytes: i64 = self.db().query_row(
            "SELECT COALESCE((SELECT SUM(LENGTH(b.data)) FROM batches b JOIN jobs j ON j.id = b.job WHERE j.owner = ?1), 0)
                  + COALESCE((SELECT SUM(LENGTH(r.data)) FROM results r
                              WHERE r.hash IN (SELECT result_hash FROM jobs WHERE owner = ?1)), 0)",
            params![owner],
            |r| r.get(0),
        )?;
        Ok(bytes as u64)
    }
}
