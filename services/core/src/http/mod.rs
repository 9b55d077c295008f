//! The HTTP API, versioned under `/v1`. Each route is registered together with its
//! `#[utoipa::path]` annotation, so the router and the OpenAPI document served at
//! `/v1/openapi.json` name the same routes, and the document's schemas come from the wire types
//! themselves. Errors are JSON `ApiError`s. Every `/v1` route but the OpenAPI document needs
//! `Authorization: Bearer TOKEN`.

mod admin;
pub mod admission;
mod jobs;
mod lab;
mod line;
mod results;
mod seqgen;
pub mod server;
mod sessions;
mod spikes;
mod web;
mod write_deadline;

use crate::auth::{Identity, Role};
use crate::error::ServiceError;
use crate::service::Service;
use axum::extract::{DefaultBodyLimit, State};
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::{Json, Router};
use futures_util::StreamExt;
use s2_proto::service::{ApiError, ErrorCode, Target};
use std::sync::{Arc, OnceLock};
use utoipa::openapi::security::{Http, HttpAuthScheme, SecurityScheme};
use utoipa::openapi::{ContentBuilder, OpenApi, Ref, ResponseBuilder};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

/// Largest accepted job submission.
pub const MAX_BODY: usize = 16 << 20;

/// Largest accepted live input message.
pub const MAX_INPUT_BODY: usize = 1 << 20;

/// Requests other than the streams (spikes, lab events) get this long.
pub const REQUEST_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(30);

#[derive(utoipa::OpenApi)]
#[openapi(
    info(title = "s2gate job service", description = "Submit spiking network jobs to a SpiNNaker2 board or its bit-exact CPU twin, follow their spikes, steer live jobs."),
    security(("bearer" = [])),
    tags(
        (name = "jobs", description = "Submission, status, results and spikes of jobs"),
        (name = "sessions", description = "Runners held for many short runs"),
        (name = "admin", description = "The operator's controls"),
        (name = "service", description = "Probes, metrics and this document"),
    )
)]
struct ApiDoc;

/// What operations share: the bearer scheme; 401 wherever a token is needed (operations that do
/// not say `security(())`), and 403 on `/v1` for a metrics token; 404 wherever a job is named; 408 when a request outlasts
/// [`REQUEST_TIMEOUT`] (all but the streams); and 500 when the service fails.
struct Common;

impl utoipa::Modify for Common {
    fn modify(&self, openapi: &mut OpenApi) {
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme("bearer", SecurityScheme::Http(Http::new(HttpAuthScheme::Bearer)));
        let refusal = |description: &str| {
            ResponseBuilder::new()
                .description(description)
                .content(
                    "application/json",
                    ContentBuilder::new().schema(Some(Ref::from_schema_name("ApiError"))).build(),
                )
                .build()
        };
        for (path, item) in &mut openapi.paths.paths {
            for operation in [&mut item.get, &mut item.put, &mut item.post, &mut item.delete].into_iter().flatten() {
                let answers = &mut operation.responses.responses;
                if operation.security.is_none() {
                    answers.insert("401".into(), refusal("unauthorized: no token or an unknown one").into());
                    if path.starts_with("/v1/") && !answers.contains_key("403") {
                        answers.insert("403".into(), refusal("forbidden: a metrics token reads /metrics only").into());
                    }
                }
                if path.starts_with("/v1/jobs/{id}") {
                    let unknown = "not_found: no such job (also for another user's job)";
                    answers.entry("404".into()).or_insert_with(|| refusal(unknown).into());
                }
                if path.starts_with("/v1/sessions/{id}") {
                    let unknown = "not_found: no such session (also for another user's session)";
                    answers.entry("404".into()).or_insert_with(|| refusal(unknown).into());
                }
                if !is_stream(path) {
                    let timeout = format!("timeout: no answer within {} s", REQUEST_TIMEOUT.as_secs());
                    answers.insert("408".into(), refusal(&timeout).into());
                }
                answers.insert("500".into(), refusal("internal: the service failed").into());
            }
        }
    }
}

/// The routes with their documentation.
fn api() -> OpenApiRouter<Arc<Service>> {
    OpenApiRouter::with_openapi(<ApiDoc as utoipa::OpenApi>::openapi())
        .routes(routes!(admin::healthz))
        .routes(routes!(admin::metrics))
        .routes(routes!(openapi_json))
        .routes(routes!(admin::board))
        .routes(routes!(lab::lab))
        .routes(routes!(lab::lab_events))
        .routes(routes!(seqgen::design))
        .routes(routes!(seqgen::trajectory))
        .routes(routes!(jobs::submit, jobs::list))
        .routes(routes!(jobs::map))
        .routes(routes!(jobs::status, jobs::cancel))
        .routes(routes!(spikes::spikes))
        .routes(routes!(jobs::result))
        .routes(routes!(jobs::spec))
        .routes(routes!(jobs::input))
        .routes(routes!(jobs::pin, jobs::unpin))
        .routes(routes!(sessions::open, sessions::list))
        .routes(routes!(sessions::status, sessions::close))
        .routes(routes!(admin::admin_state))
        .routes(routes!(admin::admin))
        .routes(routes!(admin::usage))
}

/// The OpenAPI document of the HTTP API, as every service has it (`/v1/openapi.json` narrows
/// the targets to the service's own).
pub fn openapi() -> &'static serde_json::Value {
    static DOCUMENT: OnceLock<serde_json::Value> = OnceLock::new();
    DOCUMENT.get_or_init(|| {
        let mut document = api().into_openapi();
        utoipa::Modify::modify(&Common, &mut document);
        let mut document = serde_json::to_value(document).expect("the document is JSON");
        exact_variants(&mut document);
        document
    })
}

/// serde reads an externally tagged enum from an object of exactly one key, its variant's: each
/// variant of a `oneOf` that is one required property says that it takes no other.
fn exact_variants(value: &mut serde_json::Value) {
    use serde_json::Value;
    match value {
        Value::Object(map) => {
            if let Some(Value::Array(variants)) = map.get_mut("oneOf") {
                for variant in variants.iter_mut().filter_map(Value::as_object_mut) {
                    let count = |key: &str| {
                        variant
                            .get(key)
                            .map(|v| v.as_object().map_or(v.as_array().map_or(0, Vec::len), serde_json::Map::len))
                    };
                    if count("properties") == Some(1) && count("required") == Some(1) {
                        variant.entry("additionalProperties").or_insert(Value::Bool(false));
                    }
                }
            }
            map.values_mut().for_each(exact_variants);
        }
        Value::Array(items) => items.iter_mut().for_each(exact_variants),
        _ => {}
    }
}

/// The pattern of the targets `service` takes (a board target: any board, or a lab member's).
fn targets_pattern(service: &Service) -> String {
    let names: Vec<&str> = service
        .routing
        .targets()
        .into_iter()
        .flat_map(|target| match target {
            Target::Board => vec!["board", "board:[A-Za-z0-9_-]{1,32}"],
            Target::Sim => vec!["sim"],
            Target::Any | Target::OnBoard(_) => vec!["any"],
        })
        .collect();
    format!("^({})$", names.join("|"))
}

/// This document: the routes, their parameters and answers, and the schema of every type they
/// take or give; a target is one this service takes.
#[utoipa::path(get, path = "/v1/openapi.json", tag = "service", security(()),
    responses((status = 200, description = "OpenAPI 3.1", body = Object)))]
async fn openapi_json(State(service): State<Arc<Service>>) -> Json<serde_json::Value> {
    let mut document = openapi().clone();
    document["components"]["schemas"]["Target"]["pattern"] = targets_pattern(&service).into();
    Json(document)
}

/// Routes that stream for as long as their job or their client: no time limit.
fn is_stream(path: &str) -> bool {
    path.ends_with("/spikes") || path == "/v1/lab/events"
}

/// The HTTP API of `service` and its web interface, with authentication, the request time limit
/// and body limits.
pub fn router(service: Arc<Service>) -> Router {
    let (mut routes, _) = api().split_for_parts();
    for path in web::paths() {
        routes = routes.route(path, axum::routing::get(move || async move { web::asset(path) }));
    }
    routes
        .fallback(|| async { error(ErrorCode::NotFound, "no such route: see /v1/openapi.json", None) })
        .method_not_allowed_fallback(|| async {
            error(ErrorCode::MethodNotAllowed, "the route does not take this method: see /v1/openapi.json", None)
        })
        .layer(axum::middleware::from_fn_with_state(service.clone(), authenticate))
        .layer(axum::middleware::from_fn(time_limit))
        // Each handler bounds its body itself, answering an ApiError.
        .layer(DefaultBodyLimit::disable())
        .with_state(service)
}

/// Bound every request but the streams, which last as long as their job or client.
async fn time_limit(request: axum::extract::Request, next: axum::middleware::Next) -> Response {
    if is_stream(request.uri().path()) {
        return next.run(request).await;
    }
    match tokio::time::timeout(REQUEST_TIMEOUT, next.run(request)).await {
        Ok(response) => response,
        Err(_) => error(ErrorCode::Timeout, format!("no answer within {REQUEST_TIMEOUT:?}"), None),
    }
}

/// Put the caller's [`Identity`] into the request, or answer 401; a metrics token is good for
/// `/metrics` alone (403 elsewhere). The probe and the OpenAPI document are open. The caller's
/// first request on a connection charges the connection to it, and a stream is counted among
/// the caller's streams while it lasts: past a limit, 429 (`quota_exceeded`, `field` naming the
/// limit), and a connection the caller may not hold is closed after the answer.
async fn authenticate(
    State(service): State<Arc<Service>>,
    mut request: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    let path = request.uri().path();
    let metrics = path == "/metrics";
    if !(path.starts_with("/v1/") || metrics) || path == "/v1/openapi.json" {
        return next.run(request).await;
    }
    let token = request
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer ").or_else(|| v.strip_prefix("bearer ")));
    let Some(token) = token else {
        return error(ErrorCode::Unauthorized, "missing `Authorization: Bearer TOKEN`", None);
    };
    let who = match service.auth.identify(token) {
        Some(who) if who.role == Role::Metrics && !metrics => {
            return error(ErrorCode::Forbidden, "a metrics token reads /metrics only", None)
        }
        Some(who) => who,
        None => return error(ErrorCode::Unauthorized, "unknown token", None),
    };
    // A result answer is sent from the store for as long as its client reads: counted as a stream.
    let stream = is_stream(path) || path.ends_with("/result");
    let mut permit = None;
    if let Some(connection) = request.extensions().get::<Arc<admission::Connection>>() {
        if let Err(reached) = connection.charge(&who.user, who.is_admin()) {
            let mut refused = too_many(reached);
            refused.headers_mut().insert(header::CONNECTION, header::HeaderValue::from_static("close"));
            return refused;
        }
        if stream {
            match connection.admission().stream((!who.is_admin()).then_some(who.user.as_str())) {
                Ok(held) => permit = Some(held),
                Err(reached) => return too_many(reached),
            }
        }
    }
    request.extensions_mut().insert(who);
    let response = next.run(request).await;
    match permit {
        // The stream is counted for as long as its body is sent.
        Some(permit) => response.map(|body| {
            axum::body::Body::from_stream(body.into_data_stream().map(move |chunk| {
                let _held = &permit;
                chunk
            }))
        }),
        None => response,
    }
}

/// A refusal for a caller past an admission limit.
fn too_many(reached: admission::Reached) -> Response {
    error(ErrorCode::QuotaExceeded, reached.message(), Some(reached.key().into()))
}

impl IntoResponse for ServiceError {
    fn into_response(self) -> Response {
        if let ServiceError::Store(error) = &self {
            tracing::error!(%error, "answering a request");
        }
        refusal(self.api())
    }
}

/// `error` answered with the HTTP status of its code.
fn refusal(error: ApiError) -> Response {
    let status = StatusCode::from_u16(error.code.http_status()).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
    (status, Json(error)).into_response()
}

fn error(code: ErrorCode, message: impl Into<String>, field: Option<String>) -> Response {
    refusal(ApiError { code, message: message.into(), field })
}

fn internal(e: impl std::fmt::Display) -> Response {
    error(ErrorCode::Internal, e.to_string(), None)
}

/// A body that does not decode, with the path of the field where decoding failed.
fn undecodable(e: &s2_proto::codec::CodecError) -> Response {
    refusal(ApiError::undecodable(e))
}

/// A query string that does not decode.
fn bad_query(rejection: axum::extract::rejection::QueryRejection) -> Response {
    error(ErrorCode::BadRequest, rejection.body_text(), None)
}

/// Run a request of the service (which reads or writes the store) off the runtime's threads.
async fn blocking<T: Send + 'static>(
    service: &Arc<Service>,
    request: impl FnOnce(&Service) -> Result<T, ServiceError> + Send + 'static,
) -> Result<T, Response> {
    let service = service.clone();
    match tokio::task::spawn_blocking(move || request(&service)).await {
        Ok(outcome) => outcome.map_err(IntoResponse::into_response),
        Err(e) => Err(internal(e)),
    }
}

/// The request's body, or `too_large` once it passes `limit` bytes (nothing more is read).
async fn read_body(body: axum::body::Body, limit: usize) -> Result<axum::body::Bytes, Response> {
    axum::body::to_bytes(body, limit)
        .await
        .map_err(|_| error(ErrorCode::TooLarge, format!("the request body is larger than {limit} bytes"), None))
}

/// Whether the request's `Accept` header names `media`.
fn accepts(headers: &axum::http::HeaderMap, media: &str) -> bool {
    headers.get(header::ACCEPT).and_then(|v| v.to_str().ok()).is_some_and(|v| v.contains(media))
}

/// The connection a request came on (every request the server admits carries it): what a
/// stalled answer closes.
pub(super) type On = Option<axum::Extension<Arc<admission::Connection>>>;

/// Where a follower task sends a streamed answer's pieces. A client that takes nothing is broken
/// off by the server's write deadline, which drops the answer's body: the sending then fails.
pub(super) struct Lines {
    tx: tokio::sync::mpsc::Sender<Result<String, std::io::Error>>,
}

impl Lines {
    /// Send `text`; false once the client has gone.
    async fn send(&self, text: String) -> bool {
        self.tx.send(Ok(text)).await.is_ok()
    }

    /// Completes when the client has gone.
    async fn closed(&self) {
        self.tx.closed().await;
    }
}

/// One server-sent event of a stream, as the document describes it (the events are written as
/// text): its name (`batch`, `lab`) and its data, the JSON text of what it carries (a
/// `StreamRecord`, a `LabView`).
struct ServerSentEvent;

impl utoipa::PartialSchema for ServerSentEvent {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        use utoipa::openapi::schema::{ObjectBuilder, Type};
        let text = |description: &str| ObjectBuilder::new().schema_type(Type::String).description(Some(description));
        ObjectBuilder::new()
            .property("event", text("The event's name"))
            .property("data", text("The JSON of the record it carries"))
            .required("event")
            .required("data")
            .into()
    }
}

impl utoipa::ToSchema for ServerSentEvent {}

/// A stream of server-sent events named `event` (axum's framing, with a comment every 15 s
/// while nothing else is sent, so that proxies keep a quiet stream open): each piece a follower
/// task sends into the [`Lines`] is one event's data (holding up to `backlog` for a slow
/// client), until it stops.
fn events(event: &'static str, backlog: usize) -> (Lines, Response) {
    use axum::response::sse::{Event, KeepAlive, Sse};
    let (tx, rx) = tokio::sync::mpsc::channel::<Result<String, std::io::Error>>(backlog);
    let stream = receiving(rx).map(move |item| item.map(|data| Event::default().event(event).data(data)));
    let response = Sse::new(stream).keep_alive(KeepAlive::default()).into_response();
    (Lines { tx }, response)
}

/// A streamed answer of `content_type`: what a follower task sends into the [`Lines`] (holding
/// up to `backlog` pieces for a slow client), until it stops. Not cached on the way (a stream is
/// never the same twice).
fn streamed(content_type: &'static str, backlog: usize) -> (Lines, Response) {
    let (tx, rx) = tokio::sync::mpsc::channel(backlog);
    let response = Response::builder()
        .header(header::CONTENT_TYPE, content_type)
        .header(header::CACHE_CONTROL, "no-cache")
        .body(received(rx))
        .unwrap_or_else(internal);
    (Lines { tx }, response)
}

/// A response body of what a task sends into `rx`, until it stops (an error breaks the answer
/// off).
fn received<T: Into<bytes::Bytes> + Send + 'static>(
    rx: tokio::sync::mpsc::Receiver<Result<T, std::io::Error>>,
) -> axum::body::Body {
    axum::body::Body::from_stream(receiving(rx))
}

/// What a task sends into `rx`, as a stream that ends when the task stops.
fn receiving<T>(rx: tokio::sync::mpsc::Receiver<T>) -> impl futures_util::Stream<Item = T> {
    futures_util::stream::unfold(rx, |mut rx| async move { rx.recv().await.map(|item| (item, rx)) })
}

/// A request's answer as JSON with `status`, or its refusal.
fn answer<T: serde::Serialize>(status: StatusCode, outcome: Result<T, Response>) -> Response {
    match outcome {
        Ok(value) => (status, Json(value)).into_response(),
        Err(refusal) => refusal,
    }
}

/// The caller, as [`authenticate`] found it.
type Caller = axum::Extension<Identity>;

/// The job id of a route's path: one that does not decode (not UTF-8) is refused with a JSON
/// `bad_request` naming `id`, as every other refusal is (axum's own is plain text).
pub(super) struct JobId(pub String);

impl<S: Send + Sync> axum::extract::FromRequestParts<S> for JobId {
    type Rejection = Response;

    async fn from_request_parts(parts: &mut axum::http::request::Parts, state: &S) -> Result<Self, Response> {
        match axum::extract::Path::<String>::from_request_parts(parts, state).await {
            Ok(axum::extract::Path(id)) => Ok(JobId(id)),
            Err(rejection) => Err(error(ErrorCode::BadRequest, rejection.body_text(), Some("id".into()))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_document_has_a_schema_for_every_type_it_names() {
        let document = serde_json::to_value(openapi()).unwrap();
        let text = document.to_string();
        let schemas = &document["components"]["schemas"];
        for (at, _) in text.match_indices("#/components/schemas/") {
            let name: String = text[at + 21..].chars().take_while(|c| *c != '"').collect();
            assert!(schemas[&name].is_object(), "{name} is named but has no schema");
        }
        for name in ["Submission", "Job", "JobStatus", "ApiError", "RunResult", "StreamRecord", "LiveMessage"] {
            assert!(schemas[name].is_object(), "{name} missing");
        }
        for (path, item) in document["paths"].as_object().unwrap() {
            for (method, operation) in item.as_object().unwrap() {
                let answers = &operation["responses"];
                assert!(answers["500"].is_object(), "{method} {path}");
                assert_eq!(answers["408"].is_object(), !is_stream(path), "{method} {path}");
                let authenticated = (path.starts_with("/v1/") || path == "/metrics") && !path.ends_with("openapi.json");
                assert_eq!(answers["401"].is_object(), authenticated, "{method} {path}");
                assert_eq!(answers["403"].is_object(), authenticated, "{method} {path}");
            }
        }
    }
}
