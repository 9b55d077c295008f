//! The HTTP/1 server under the API: every connection must send its request head within the
//! header timeout (an idle keep-alive connection too, waiting for its next request), and each
//! is admitted by the [`Admission`] ledger — which closes the anonymous connection that has
//! waited longest for a head when a new one needs its room, and refuses one only when every
//! connection is busy or charged to a caller. A connection whose writes wait for the stall
//! timeout is broken off (`write_deadline.rs`).

pub use super::admission::HttpLimits;
use super::admission::{Admission, Connection};
use super::write_deadline::WriteDeadline;
use axum::Router;
use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
use hyper_util::server::conn::auto;
use std::convert::Infallible;
use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::time::Duration;

/// How long open connections (spike streams) get to finish once the server stops.
const DRAIN: Duration = Duration::from_secs(5);

/// Serve `app` on `listener` under `limits` until `shutdown` completes.
pub async fn serve(
    app: Router,
    listener: tokio::net::TcpListener,
    limits: HttpLimits,
    shutdown: impl Future<Output = ()> + Send + 'static,
) {
    let admission = Admission::new(limits);
    let mut builder = auto::Builder::new(TokioExecutor::new()).http1_only();
    builder.http1().timer(TokioTimer::new()).header_read_timeout(limits.header_timeout).keep_alive(true);
    let graceful = hyper_util::server::graceful::GracefulShutdown::new();
    tokio::pin!(shutdown);
    loop {
        let (stream, peer) = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok(accepted) => accepted,
                Err(error) => {
                    // Out of file descriptors and the like: wait rather than spin.
                    tracing::warn!(%error, "accepting a connection");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
            () = &mut shutdown => break,
        };
        let Some(connection) = admission.accept(peer.ip()) else {
            tracing::warn!(max = limits.max_connections, %peer, "connection refused: every connection is in use");
            drop(stream);
            continue;
        };
        let service = Admitted { app: app.clone(), connection: connection.clone() };
        let served = builder
            .serve_connection_with_upgrades(TokioIo::new(WriteDeadline::new(stream, limits.stream_stall)), service);
        let served = graceful.watch(served.into_owned());
        tokio::spawn(async move {
            tokio::select! {
                _ = served => {}
                () = connection.closed() => tracing::debug!(%peer, "closed a connection: for room, or stalled"),
            }
        });
    }
    if tokio::time::timeout(DRAIN, graceful.shutdown()).await.is_err() {
        tracing::info!("open connections closed after {DRAIN:?}");
    }
}

/// `app` serving one admitted connection: each request carries the connection (for the
/// authentication to charge it), which is busy while the request is answered.
#[derive(Clone)]
struct Admitted {
    app: Router,
    connection: Arc<Connection>,
}

impl hyper::service::Service<hyper::Request<hyper::body::Incoming>> for Admitted {
    type Response = axum::response::Response;
    type Error = Infallible;
    type Future = Pin<Box<dyn Future<Output = Result<Self::Response, Infallible>> + Send>>;

    fn call(&self, mut request: hyper::Request<hyper::body::Incoming>) -> Self::Future {
        use tower::ServiceExt;
        let busy = self.connection.busy();
        request.extensions_mut().insert(self.connection.clone());
        let app = self.app.clone();
        Box::pin(async move {
            let response = app.oneshot(request.map(axum::body::Body::new)).await;
            drop(busy);
            response
        })
    }
}
