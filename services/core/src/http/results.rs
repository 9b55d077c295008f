//! A completed job's result, answered from the store a page of batches at a time: JSON (the
//! same bytes as the whole `RunResult` serialised at once) or NDJSON (its `StreamRecord`s). An
//! answer holds the result's own record (voltage traces, summary), one page of batches and a
//! few chunks on their way; all answers under way together hold at most [`BUDGET`], later ones
//! waiting their turn.

use s2_proto::{RunResult, SpikeBatch, StreamRecord};
use std::io::{self, Write};
use std::time::{Duration, Instant};

/// Memory the result answers under way may hold together, in bytes.
pub(super) const BUDGET: usize = 256 << 20;

/// Bytes an answer hands to the connection at a time.
const CHUNK: usize = 64 << 10;

/// Chunks waiting for a slow client.
pub(super) const BACKLOG: usize = 4;

/// Batches read from the store at a time, at most, and the stored bytes after which a page ends.
pub(super) const PAGE: (u32, u64) = (256, 1 << 20);

/// The budget's unit: permits are KiB.
const KIB: usize = 1 << 10;

/// The answers' shared budget, in KiB.
pub(super) static ANSWERS: tokio::sync::Semaphore = tokio::sync::Semaphore::const_new(BUDGET / KIB);

/// The KiB of the budget an answer of a result whose record is `record_bytes` stored bytes
/// holds: the record read and decoded, a page of batches decoded (a spike event of 12 bytes is
/// stored in 3 to 6), the chunks on their way (at most the whole budget, so that a result
/// larger than it is answered alone).
pub(super) fn cost_kib(record_bytes: u64) -> u32 {
    let bytes = 2 * record_bytes as usize + 4 * PAGE.1 as usize + (BACKLOG + 1) * CHUNK;
    bytes.div_ceil(KIB).min(BUDGET / KIB) as u32
}

/// Write `result` (its batches, if it holds none, from `pages`: each call gives the page from
/// a sequence number on, empty at the end) to `out` as JSON, or as NDJSON records. The record's
/// traces are let go as they are written.
pub(super) fn write(
    mut result: RunResult,
    mut pages: impl FnMut(u64) -> io::Result<Vec<SpikeBatch>>,
    ndjson: bool,
    out: &mut impl Write,
) -> io::Result<()> {
    // A result stored before batches were kept apart holds its own (and the store may still
    // keep copies beside it): those alone are the result's.
    let held = std::mem::take(&mut result.batches);
    let from_store = held.is_empty();
    let mut held = Some(held).filter(|b| !b.is_empty());
    let mut next = 0;
    let mut batches = std::iter::from_fn(move || {
        if let Some(held) = held.take() {
            return Some(Ok(held));
        }
        if !from_store {
            return None;
        }
        match pages(next) {
            Ok(page) if page.is_empty() => None,
            Ok(page) => {
                next = page.last().map_or(next, |b| b.seq + 1);
                Some(Ok(page))
            }
            Err(error) => Some(Err(error)),
        }
    });
    let voltages = std::mem::take(&mut result.voltages);
    if ndjson {
        let header = StreamRecord::Header {
            format: result.format,
            job_name: result.job_name,
            populations: result.populations,
            sizes: result.sizes,
        };
        line(out, &header)?;
        for page in batches {
            for batch in page? {
                line(out, &StreamRecord::Batch(batch))?;
            }
        }
        for trace in voltages {
            line(out, &StreamRecord::Voltage(trace))?;
        }
        return line(out, &StreamRecord::Summary(result.summary));
    }
    // `RunResult`'s fields in its order, as serde writes them.
    out.write_all(b"{\"format\":")?;
    serde_json::to_writer(&mut *out, &result.format)?;
    out.write_all(b",\"job_name\":")?;
    serde_json::to_writer(&mut *out, &result.job_name)?;
    out.write_all(b",\"populations\":")?;
    serde_json::to_writer(&mut *out, &result.populations)?;
    out.write_all(b",\"sizes\":")?;
    serde_json::to_writer(&mut *out, &result.sizes)?;
    out.write_all(b",\"batches\":[")?;
    let mut first = true;
    for page in batches.by_ref() {
        for batch in page? {
            if !std::mem::take(&mut first) {
                out.write_all(b",")?;
            }
            serde_json::to_writer(&mut *out, &batch)?;
        }
    }
    out.write_all(b"],\"voltages\":[")?;
    for (k, trace) in voltages.into_iter().enumerate() {
        if k > 0 {
            out.write_all(b",")?;
        }
        serde_json::to_writer(&mut *out, &trace)?;
    }
    out.write_all(b"],\"summary\":")?;
    serde_json::to_writer(&mut *out, &result.summary)?;
    out.write_all(b"}")
}

fn line(out: &mut impl Write, record: &StreamRecord) -> io::Result<()> {
    serde_json::to_writer(&mut *out, record)?;
    out.write_all(b"\n")
}

/// A writer that hands what it is given to a response body in [`CHUNK`]s, waiting for a slow
/// client at most `stall` for each (then it fails with `TimedOut`; a gone client: `BrokenPipe`).
pub(super) struct Chunks {
    tx: tokio::sync::mpsc::Sender<Result<bytes::Bytes, io::Error>>,
    buffer: Vec<u8>,
    stall: Duration,
}

impl Chunks {
    /// A writer into `tx`.
    pub(super) fn new(tx: tokio::sync::mpsc::Sender<Result<bytes::Bytes, io::Error>>, stall: Duration) -> Chunks {
        Chunks { tx, buffer: Vec::with_capacity(CHUNK), stall }
    }

    fn send(&mut self) -> io::Result<()> {
        let chunk = bytes::Bytes::from(std::mem::replace(&mut self.buffer, Vec::with_capacity(CHUNK)));
        self.deliver(Ok(chunk))
    }

    /// End the answer with `error`, within the stall timeout: the connection is then broken off,
    /// so the client sees a cut answer, not a complete one.
    pub(super) fn fail(&mut self, error: io::Error) {
        let _ = self.deliver(Err(error));
    }

    /// Hand `item` to the body, waiting at most the stall timeout for room.
    fn deliver(&mut self, mut item: Result<bytes::Bytes, io::Error>) -> io::Result<()> {
        let deadline = Instant::now() + self.stall;
        loop {
            match self.tx.try_send(item) {
                Ok(()) => return Ok(()),
                Err(tokio::sync::mpsc::error::TrySendError::Closed(_)) => return Err(io::ErrorKind::BrokenPipe.into()),
                Err(tokio::sync::mpsc::error::TrySendError::Full(back)) if Instant::now() < deadline => {
                    item = back;
                    std::thread::sleep(Duration::from_millis(2));
                }
                Err(tokio::sync::mpsc::error::TrySendError::Full(_)) => return Err(io::ErrorKind::TimedOut.into()),
            }
        }
    }
}

impl Write for Chunks {
    fn write(&mut self, data: &[u8]) -> io::Result<usize> {
        self.buffer.extend_from_slice(data);
        if self.buffer.len() >= CHUNK {
            self.send()?;
        }
        Ok(data.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        if self.buffer.is_empty() {
            return Ok(());
        }
        self.send()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use s2_proto::{PopulationCount, RunSummary, SpikeEvent, VoltageTrace};

    fn result() -> RunResult {
        let batches = (0..7)
            .map(|seq| SpikeBatch {
                seq,
                step_start: seq as u32 * 3,
                step_end: seq as u32 * 3 + 3,
                spikes: (0..seq as u32)
                    .map(|n| SpikeEvent { step: seq as u32 * 3, population: 1, neuron: n })
                    .collect(),
            })
            .collect();
        let values = vec![0.5, -0.0, f32::INFINITY, f32::from_bits(0x7fc0_0001), 1e-40];
        RunResult {
            format: s2_proto::FORMAT_VERSION,
            job_name: "a \"quoted\" name".into(),
            populations: vec!["p".into(), "q".into()],
            sizes: vec![3, 9],
            batches,
            voltages: vec![
                VoltageTrace { population: "p".into(), neuron: 0, values: values.clone() },
                VoltageTrace { population: "q".into(), neuron: 8, values },
            ],
            summary: RunSummary {
                engine: "fast".into(),
                steps: 21,
                spike_counts: vec![PopulationCount { population: "q".into(), spikes: 21 }],
                total_spikes: 21,
                engine_wall_s: 0.25,
                us_per_step: 1.5,
                steps_per_s: 7e5,
            },
        }
    }

    /// `result` written from pages of `page` batches, as the store would give them.
    fn written(result: &RunResult, page: usize, ndjson: bool) -> Vec<u8> {
        let record = RunResult { batches: Vec::new(), ..result.clone() };
        let stored = result.batches.clone();
        let pages = |from: u64| Ok(stored.iter().filter(|b| b.seq >= from).take(page).cloned().collect());
        let mut out = Vec::new();
        write(record, pages, ndjson, &mut out).unwrap();
        out
    }

    #[test]
    fn a_result_written_a_page_at_a_time_is_the_bytes_of_the_whole_one() {
        let result = result();
        let mut ndjson = Vec::new();
        result.write_ndjson(&mut ndjson).unwrap();
        for page in [1, 2, 7, 100] {
            assert_eq!(written(&result, page, false), serde_json::to_vec(&result).unwrap(), "page {page}");
            assert_eq!(written(&result, page, true), ndjson, "page {page}");
        }
        // A result that holds its batches itself (stored before batches were kept apart), with
        // copies of them still in the store: sent once.
        let mut out = Vec::new();
        let copies = result.batches.clone();
        write(result.clone(), |_| Ok(copies.clone()), false, &mut out).unwrap();
        assert_eq!(out, serde_json::to_vec(&result).unwrap());
        let empty = RunResult { batches: Vec::new(), voltages: Vec::new(), ..result };
        assert_eq!(written(&empty, 3, false), serde_json::to_vec(&empty).unwrap());
    }

    #[test]
    fn a_store_error_mid_answer_ends_it_with_the_error() {
        let mut calls = 0;
        let pages = |_| {
            calls += 1;
            if calls == 1 {
                Ok(result().batches[..2].to_vec())
            } else {
                Err(io::Error::other("the store failed"))
            }
        };
        let error = write(RunResult { batches: Vec::new(), ..result() }, pages, true, &mut Vec::new()).unwrap_err();
        assert_eq!(error.to_string(), "the store failed");
    }

    #[test]
    fn chunks_wait_for_a_slow_client_only_so_long_and_say_when_it_has_gone() {
        let (tx, mut rx) = tokio::sync::mpsc::channel(1);
        let mut chunks = Chunks::new(tx, Duration::from_millis(50));
        chunks.write_all(&[1; CHUNK]).unwrap();
        let started = Instant::now();
        let stalled = chunks.write_all(&[2; CHUNK]).unwrap_err();
        assert_eq!(stalled.kind(), io::ErrorKind::TimedOut);
        assert!(started.elapsed() >= Duration::from_millis(50));
        assert_eq!(rx.try_recv().unwrap().unwrap().len(), CHUNK);
        drop(rx);
        chunks.write_all(b"x").unwrap();
        assert_eq!(chunks.flush().unwrap_err().kind(), io::ErrorKind::BrokenPipe);
    }

    #[test]
    fn an_answer_costs_its_record_twice_and_a_page_and_never_more_than_the_budget() {
        assert_eq!(cost_kib(0) as usize, (4 * PAGE.1 as usize + (BACKLOG + 1) * CHUNK) / KIB);
        assert_eq!(cost_kib(10 << 20) as usize - cost_kib(0) as usize, 20 << 10);
        assert_eq!(cost_kib(u64::MAX / 4) as usize, BUDGET / KIB);
    }
}
