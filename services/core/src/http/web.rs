//! The web interface: one page and its script and style, built into the binary (no build step,
//! nothing fetched from elsewhere). The page signs in with a token it keeps in the tab's session
//! storage and calls the public `/v1` API with it, as any client does; nothing secret is in what
//! is served here, so these routes need no token.

use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};

/// What the page may load and contact: only this service; no inline script or style, no frames.
pub(super) const CONTENT_SECURITY_POLICY: &str = "default-src 'none'; script-src 'self'; style-src 'self'; \
     img-src 'self' data: blob:; connect-src 'self'; form-action 'none'; frame-ancestors 'none'; base-uri 'none'";

/// The content type of the script's modules.
const JAVASCRIPT: &str = "text/javascript; charset=utf-8";

/// The interface's files: path, content type, contents.
const ASSETS: [(&str, &str, &str); 11] = [
    ("/", "text/html; charset=utf-8", include_str!("web/index.html")),
    // The script's modules: app.js routes, core.js is what the pages share, a module per page.
    ("/ui/app.js", JAVASCRIPT, include_str!("web/app.js")),
    ("/ui/core.js", JAVASCRIPT, include_str!("web/core.js")),
    ("/ui/lab.js", JAVASCRIPT, include_str!("web/lab.js")),
    ("/ui/jobs.js", JAVASCRIPT, include_str!("web/jobs.js")),
    ("/ui/job.js", JAVASCRIPT, include_str!("web/job.js")),
    ("/ui/submit.js", JAVASCRIPT, include_str!("web/submit.js")),
    ("/ui/admin.js", JAVASCRIPT, include_str!("web/admin.js")),
    ("/ui/app.css", "text/css; charset=utf-8", include_str!("web/app.css")),
    ("/ui/icon.svg", "image/svg+xml", include_str!("web/icon.svg")),
    // The submit page's examples: the repository's example jobs.
    (
        "/ui/examples.json",
        "application/json",
        concat!(
            "[",
            include_str!("../../../../examples/self_exciting.json"),
            ",",
            include_str!("../../../../examples/relay.json"),
            ",",
            include_str!("../../../../examples/wta5.json"),
            "]"
        ),
    ),
];

/// The paths the interface is served under.
pub(super) fn paths() -> impl Iterator<Item = &'static str> {
    ASSETS.iter().map(|(path, ..)| *path)
}

/// The file at `path`, with the headers that keep it to itself.
pub(super) fn asset(path: &str) -> Response {
    let Some((_, content_type, body)) = ASSETS.iter().find(|(p, ..)| *p == path) else {
        return StatusCode::NOT_FOUND.into_response();
    };
    let mut response = (*body).into_response();
    let headers = response.headers_mut();
    headers.insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type));
    headers.insert(header::CONTENT_SECURITY_POLICY, HeaderValue::from_static(CONTENT_SECURITY_POLICY));
    headers.insert(header::X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff"));
    headers.insert(header::REFERRER_POLICY, HeaderValue::from_static("no-referrer"));
    headers.insert(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY"));
    // A new binary may bring a new page: the browser asks again each time (they are small).
    headers.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    response
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_page_loads_nothing_from_elsewhere_and_runs_no_inline_code() {
        let page = ASSETS[0].2;
        for forbidden in ["http://", "https://", "<style", "style=", "onclick", "onload", "javascript:"] {
            assert!(!page.contains(forbidden), "index.html contains {forbidden:?}");
        }
        assert!(page.contains("<script type=\"module\" src=\"/ui/app.js\""), "the script is a file of its own");
        assert!(!page.contains("<script>"), "no inline script");
        let modules: Vec<_> = ASSETS.iter().filter(|(_, kind, _)| *kind == JAVASCRIPT).collect();
        assert_eq!(modules.len(), 7, "app.js, core.js and a module per page");
        for (path, _, script) in modules {
            for forbidden in [
                "http://",
                "https://",
                "eval(",
                "new Function",
                "innerHTML",
                "outerHTML",
                "insertAdjacentHTML",
                "document.write",
                "localStorage",
            ] {
                assert!(!script.contains(forbidden), "{path} contains {forbidden:?}");
            }
        }
    }
}
