//! The service itself: the probe, metrics, its description, and the operator's controls.

use super::{answer, blocking, Caller};
use crate::auth::Role;
use crate::error::ServiceError;
use crate::service::Service;
use axum::extract::{Path, State};
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Extension;
use s2_proto::service::{AdminAction, AdminState, ApiError, OwnerUsage, ServiceDescription};
use std::sync::Arc;

/// Liveness probe.
#[utoipa::path(get, path = "/healthz", tag = "service", security(()),
    responses((status = 200, description = "The service answers", body = String, content_type = "text/plain")))]
pub(super) async fn healthz() -> &'static str {
    "ok\n"
}

/// Prometheus metrics: jobs by state, queued jobs per owner (admins only), board utilisation
/// and faults, per-phase time histograms.
///
/// For an admin token or a token of the `metrics` role (which reads this and nothing else).
#[utoipa::path(get, path = "/metrics", tag = "service",
    responses(
        (status = 200, description = "OpenMetrics text exposition", body = String, content_type = crate::metrics::CONTENT_TYPE),
        (status = 403, description = "forbidden: neither an admin nor a metrics token", body = ApiError),
    ))]
pub(super) async fn metrics(State(service): State<Arc<Service>>, Extension(who): Caller) -> Response {
    let owners = match who.role {
        Role::Admin => true,
        Role::Metrics => false,
        Role::User => return ServiceError::Forbidden("metrics: an admin or metrics token".into()).into_response(),
    };
    match blocking(&service, move |s| s.metrics_text(owners).map_err(ServiceError::from)).await {
        Ok(text) => ([(header::CONTENT_TYPE, crate::metrics::CONTENT_TYPE)], text).into_response(),
        Err(refusal) => refusal,
    }
}

/// The service: the targets it runs, its chip's limits, its queue and admin state.
#[utoipa::path(get, path = "/v1/board", tag = "service",
    responses(
        (status = 200, description = "The service", body = ServiceDescription),
    ))]
pub(super) async fn board(State(service): State<Arc<Service>>, Extension(_): Caller) -> Response {
    answer(StatusCode::OK, blocking(&service, |s| s.describe().map_err(ServiceError::from)).await)
}

/// Admin: whether the queue is paused or draining and the board quarantined.
#[utoipa::path(get, path = "/v1/admin", tag = "admin",
    responses(
        (status = 200, description = "The admin state", body = AdminState),
        (status = 403, description = "forbidden: the caller is not an admin", body = ApiError),
    ))]
pub(super) async fn admin_state(State(service): State<Arc<Service>>, Extension(who): Caller) -> Response {
    answer(StatusCode::OK, blocking(&service, move |s| s.admin(&who, AdminAction::State)).await)
}

/// Admin: act on the service.
///
/// `pause`: workers take no new jobs. `resume`: undo pause and drain. `drain`: refuse new
/// submissions (503 `draining`); queued jobs still run. `quarantine`: take the board out of
/// service (`target: any` goes to the CPU twin). `release`: put a quarantined board back.
#[utoipa::path(post, path = "/v1/admin/{action}", tag = "admin",
    params(("action" = String, Path, description = "pause, resume, drain, quarantine or release")),
    responses(
        (status = 200, description = "The admin state after the action", body = AdminState),
        (status = 403, description = "forbidden: the caller is not an admin", body = ApiError),
        (status = 404, description = "not_found: no such action", body = ApiError),
    ))]
pub(super) async fn admin(
    State(service): State<Arc<Service>>,
    Extension(who): Caller,
    Path(action): Path<String>,
) -> Response {
    match AdminAction::parse(&action).filter(|&a| a != AdminAction::State) {
        Some(action) => answer(StatusCode::OK, blocking(&service, move |s| s.admin(&who, action)).await),
        None => ServiceError::NoSuchAction(action).into_response(),
    }
}

/// Each owner's board time over the last hour and day, and their queued jobs (admins only).
#[utoipa::path(get, path = "/v1/admin/usage", tag = "admin",
    responses(
        (status = 200, description = "Usage per owner", body = [OwnerUsage]),
        (status = 403, description = "forbidden: the caller is not an admin", body = ApiError),
    ))]
pub(super) async fn usage(State(service): State<Arc<Service>>, Extension(who): Caller) -> Response {
    answer(StatusCode::OK, blocking(&service, move |s| s.usage(&who)).await)
}
