//! A job's spike batches: stored as they are made, read back in pages.

use super::{Store, StoreError};
use rusqlite::params;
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
        let mut db = self.db();
        let tx = db.transaction()?;
        for (seq, bytes) in batches {
            tx.execute("INSERT OR REPLACE INTO batches VALUES (?1, ?2, ?3)", params![id, *seq as i64, bytes])?;
        }
        tx.commit()?;
        Ok(())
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
        let db = self.db();
        let mut q = db.prepare("SELECT data FROM batches WHERE job = ?1 AND seq >= ?2 ORDER BY seq LIMIT ?3")?;
        let mut rows = q.query(params![id, from_seq, count])?;
        let (mut page, mut taken) = (Vec::new(), 0u64);
        // Rows are read one by one: stopping early reads no more of them.
        while taken < bytes {
            let Some(row) = rows.next()? else { break };
            let data = row.get_ref(0)?.as_blob().map_err(rusqlite::Error::from)?;
            taken += data.len() as u64;
            page.push(codec::from_postcard(data).map_err(|e| StoreError::Corrupt(format!("batch of {id}: {e}")))?);
        }
        Ok(page)
    }
}
