//! A connection whose client stops taking what the server writes is broken off: every write (and
//! flush) that waits longer than the stall timeout for room in the socket fails with `TimedOut`,
//! which ends the connection with whatever answer or stream it carries. One rule at the socket,
//! so that no kind of answer (spike streams, lab events and their keep-alives, results) can hold
//! a connection and its task for ever behind a client that reads nothing.

use std::future::Future;
use std::io;
use std::pin::Pin;
use std::task::{Context, Poll};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::time::Sleep;

/// `io`, whose writes may wait at most `stall` each.
pub(super) struct WriteDeadline<IO> {
    io: IO,
    stall: Duration,
    /// Running while a write waits for room; none while writes go through.
    waiting: Option<Pin<Box<Sleep>>>,
}

impl<IO> WriteDeadline<IO> {
    pub(super) fn new(io: IO, stall: Duration) -> Self {
        WriteDeadline { io, stall, waiting: None }
    }

    /// What a write that ended `outcome` means: done (its timer stops), or still waiting —
    /// unless it has waited for the stall timeout, when it fails.
    fn within_deadline<T>(&mut self, cx: &mut Context<'_>, outcome: Poll<io::Result<T>>) -> Poll<io::Result<T>> {
        if outcome.is_ready() {
            self.waiting = None;
            return outcome;
        }
        let stall = self.stall;
        let waiting = self.waiting.get_or_insert_with(|| Box::pin(tokio::time::sleep(stall)));
        match waiting.as_mut().poll(cx) {
            Poll::Ready(()) => Poll::Ready(Err(io::Error::new(
                io::ErrorKind::TimedOut,
                format!("the client took nothing for {stall:?}"),
            ))),
            Poll::Pending => Poll::Pending,
        }
    }
}

impl<IO: AsyncRead + Unpin> AsyncRead for WriteDeadline<IO> {
    fn poll_read(mut self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &mut ReadBuf<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.io).poll_read(cx, buf)
    }
}

impl<IO: AsyncWrite + Unpin> AsyncWrite for WriteDeadline<IO> {
    fn poll_write(mut self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &[u8]) -> Poll<io::Result<usize>> {
        let outcome = Pin::new(&mut self.io).poll_write(cx, buf);
        self.within_deadline(cx, outcome)
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        let outcome = Pin::new(&mut self.io).poll_write_vectored(cx, bufs);
        self.within_deadline(cx, outcome)
    }

    fn is_write_vectored(&self) -> bool {
        self.io.is_write_vectored()
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        let outcome = Pin::new(&mut self.io).poll_flush(cx);
        self.within_deadline(cx, outcome)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.io).poll_shutdown(cx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::io::{AsyncReadExt, AsyncWriteExt};

    #[tokio::test(start_paused = true)]
    async fn a_write_the_peer_leaves_waiting_fails_at_the_stall_timeout_and_one_it_takes_goes_through() {
        let (near, mut far) = tokio::io::duplex(64);
        let mut guarded = WriteDeadline::new(near, Duration::from_secs(3));
        // The peer takes what fits, slowly but within the timeout each time: no failure.
        for _ in 0..5 {
            guarded.write_all(&[1; 64]).await.unwrap();
            tokio::time::sleep(Duration::from_secs(2)).await;
            let mut taken = [0; 64];
            far.read_exact(&mut taken).await.unwrap();
        }
        // Then it stops reading: the write that finds no room fails after 3 s, not before.
        let started = tokio::time::Instant::now();
        let stalled = guarded.write_all(&[2; 128]).await.unwrap_err();
        assert_eq!(stalled.kind(), io::ErrorKind::TimedOut);
        assert_eq!(started.elapsed(), Duration::from_secs(3));
    }
}
