//! A job's spike batches: stored as they are made, read back in pages.

use super::sql::args;
use super::{Store, StoreError};
use s2_proto::{codec, SpikeBatch};

/// A spike batch as the store keeps it: its sequence number and its postcard bytes (encoded
/// once, by whoever also needs its size).
pub type EncodedBatch = (u64, Vec<u8>);

impl Store {
    /// Store batches of a job in one transaction (one disk sync).
    pub fn put_batches<'a>(
        &self,
        id: &str,
        batches: impl IntoIterator<Item = &'a EncodedBatch>,
    ) -> Result<(), StoreError> {
        self.transaction(|tx| {
            for (seq, bytes) in batches {
                tx.execute(
                    "INSERT INTO batches (job, seq, data) VALUES (?1, ?2, ?3)
                     ON CONFLICT (job, seq) DO UPDATE SET data = excluded.data",
                    args![id, *seq, bytes],
                )?;
            }
            Ok(())
        })
    }

    /// A job's stored batches from sequence number `from_seq` on, in order.
    pub fn batches_from(&self, id: &str, from_seq: u64) -> Result<Vec<SpikeBatch>, StoreError> {
        self.batches_page(id, from_seq, u32::MAX, u64::MAX)
    }

    /// A job's stored batches from sequence number `from_seq` on, in order: at most `count`,
    /// and none after the one that brings the page to `bytes` stored bytes (a follower's
    /// cursor holds a page, never the run).
    pub fn batches_page(&self, id: &str, from_seq: u64, count: u32, bytes: u64) -> Result<Vec<SpikeBatch>, StoreError> {
        // Past i64::MAX there is no batch (sequence numbers count batches from 0).
        let Ok(from_seq) = i64::try_from(from_seq) else { return Ok(Vec::new()) };
        // The sizes first, so that only the batches of the page are read: one batch may be
        // megabytes.
        let sizes = self.session(|s| {
            s.query(
                "SELECT LENGTH(data) FROM batches WHERE job = ?1 AND seq >= ?2 ORDER BY seq LIMIT ?3",
                args![id, from_seq, count],
            )
        })?;
        let (mut rows, mut taken) = (0u32, 0u64);
        for size in &sizes {
            if taken >= bytes {
                break;
            }
            taken += size.get::<u64>(0)?;
            rows += 1;
        }
        if rows == 0 {
            return Ok(Vec::new());
        }
        let rows = self.session(|s| {
            s.query(
                "SELECT data FROM batches WHERE job = ?1 AND seq >= ?2 ORDER BY seq LIMIT ?3",
                args![id, from_seq, rows],
            )
        })?;
        let mut page = Vec::with_capacity(rows.len());
        // Each batch's bytes are let go once it is decoded.
        for mut row in rows {
            let data = row.take_blob(0)?;
            page.push(codec::from_postcard(&data).map_err(|e| StoreError::Corrupt(format!("batch of {id}: {e}")))?);
        }
        Ok(page)
    }
}
