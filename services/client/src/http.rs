//! The HTTP API client.

use crate::{ClientError, JobService};
use s2_proto::service::{AdminState, ApiError, JobStatus, SessionRequest, SessionStatus, Submission};
use s2_proto::{codec, RunResult, SpikeBatch, StreamRecord};
use std::io::{BufRead, BufReader, Read};

/// A client of one service's HTTP API, e.g.
/// `HttpClient::new("http://127.0.0.1:8080").with_token(token)`.
pub struct HttpClient {
    /// Base URL of the service without a trailing `/`, e.g. `http://127.0.0.1:8080`.
    pub base: String,
    token: Option<String>,
}

fn failure(error: ureq::Error) -> ClientError {
    match error {
        ureq::Error::Status(code, response) => {
            let text = response.into_string().unwrap_or_default();
            match serde_json::from_str::<ApiError>(&text) {
                Ok(e) => ClientError::Api(e),
                Err(_) => ClientError::Transport(format!("HTTP {code}: {text}")),
            }
        }
        other => ClientError::Transport(other.to_string()),
    }
}

fn body(response: ureq::Response) -> Result<String, ClientError> {
    // Results can be large: read the whole body rather than `into_string`'s 10 MB.
    let mut text = String::new();
    response.into_reader().read_to_string(&mut text).map_err(|e| ClientError::Transport(e.to_string()))?;
    Ok(text)
}

fn decode<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, ClientError> {
    codec::from_json(text).map_err(|e| ClientError::Decode(e.to_string()))
}

impl HttpClient {
    /// A client of the service at `base` (a trailing `/` is dropped), sending no token.
    pub fn new(base: &str) -> HttpClient {
        HttpClient { base: base.trim_end_matches('/').to_string(), token: None }
    }

    /// Send `token` as `Authorization: Bearer`.
    pub fn with_token(mut self, token: &str) -> HttpClient {
        self.token = Some(token.trim().to_string());
        self
    }

    fn request(&self, method: &str, path: &str) -> ureq::Request {
        let request = ureq::request(method, &format!("{}{path}", self.base));
        match &self.token {
            Some(token) => request.set("authorization", &format!("Bearer {token}")),
            None => request,
        }
    }

    fn call<T: serde::de::DeserializeOwned>(&self, method: &str, path: &str) -> Result<T, ClientError> {
        decode(&body(self.request(method, path).call().map_err(failure)?)?)
    }

    /// The lab as this caller may see it: every service of the lab, the queue, the board's
    /// last hour (`GET /v1/lab`).
    pub fn lab(&self) -> Result<s2_proto::service::LabView, ClientError> {
        self.call("GET", "/v1/lab")
    }

    /// Ask for a session (`POST /v1/sessions`): queued until its runner is free. Runs go in
    /// with its id in [`Submission::session`].
    pub fn open_session(&self, request: &SessionRequest) -> Result<SessionStatus, ClientError> {
        let response = self
            .request("POST", "/v1/sessions")
            .set("content-type", "application/json")
            .send_string(&codec::to_json(request))
            .map_err(failure)?;
        decode(&body(response)?)
    }

    /// Session `id` (`GET /v1/sessions/{id}`).
    pub fn session(&self, id: &str) -> Result<SessionStatus, ClientError> {
        self.call("GET", &format!("/v1/sessions/{id}"))
    }

    /// The caller's sessions, closed ones too if `closed` (`GET /v1/sessions`).
    pub fn sessions(&self, closed: bool) -> Result<Vec<SessionStatus>, ClientError> {
        self.call("GET", &format!("/v1/sessions?closed={closed}"))
    }

    /// Close session `id` (`DELETE /v1/sessions/{id}`): at once if queued, after the run under
    /// way if open.
    pub fn close_session(&self, id: &str) -> Result<SessionStatus, ClientError> {
        self.call("DELETE", &format!("/v1/sessions/{id}"))
    }
}

impl JobService for HttpClient {
    fn submit(&self, submission: &Submission) -> Result<JobStatus, ClientError> {
        let response = self
            .request("POST", "/v1/jobs")
            .set("content-type", "application/json")
            .send_string(&codec::to_json(submission))
            .map_err(failure)?;
        decode(&body(response)?)
    }

    fn status(&self, id: &str) -> Result<JobStatus, ClientError> {
        self.call("GET", &format!("/v1/jobs/{id}"))
    }

    fn list(&self) -> Result<Vec<JobStatus>, ClientError> {
        self.call("GET", "/v1/jobs")
    }

    fn cancel(&self, id: &str) -> Result<JobStatus, ClientError> {
        self.call("DELETE", &format!("/v1/jobs/{id}"))
    }

    fn result(&self, id: &str) -> Result<RunResult, ClientError> {
        self.call("GET", &format!("/v1/jobs/{id}/result"))
    }

    fn admin(&self, action: &str) -> Result<AdminState, ClientError> {
        match action {
            "state" => self.call("GET", "/v1/admin"),
            action => self.call("POST", &format!("/v1/admin/{action}")),
        }
    }

    /// Stream the job's spike batches from `from_seq` until it ends, checking the sequence.
    fn follow(&self, id: &str, from_seq: u64, on_batch: &mut dyn FnMut(SpikeBatch)) -> Result<(), ClientError> {
        let response =
            self.request("GET", &format!("/v1/jobs/{id}/spikes?from_seq={from_seq}")).call().map_err(failure)?;
        let mut expected = from_seq;
        for line in BufReader::new(response.into_reader()).lines() {
            let line = line.map_err(|e| ClientError::Transport(e.to_string()))?;
            if line.is_empty() {
                continue;
            }
            match decode::<StreamRecord>(&line)? {
                StreamRecord::Batch(batch) => {
                    if batch.seq != expected {
                        return Err(ClientError::Gap { expected, got: batch.seq });
                    }
                    expected += 1;
                    on_batch(batch);
                }
                other => return Err(ClientError::Decode(format!("unexpected record {other:?}"))),
            }
        }
        Ok(())
    }
}
