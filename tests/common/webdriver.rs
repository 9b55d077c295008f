//! A headless Chromium driven over W3C WebDriver by `chromedriver`: the few commands the browser
//! tests use (navigate, find, click, type, run a script, resize, screenshot), as JSON over HTTP.

use crate::{free_port, Running};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The Debian packages the browser tests need.
pub const PACKAGES: &str = "chromium chromium-driver";

/// Where Debian puts the browser and its driver.
const CHROMIUM: &str = "/usr/bin/chromium";
const CHROMEDRIVER: &str = "/usr/bin/chromedriver";

/// The key under which WebDriver names an element.
const ELEMENT: &str = "element-6066-11e4-a52e-4f735466cecf";

/// A browser session; the browser and its driver end when it is dropped.
pub struct Browser {
    url: String,
    session: String,
    /// Where the browser saves downloads.
    pub downloads: PathBuf,
    _driver: Running,
}

/// An element of the page.
#[derive(Clone)]
pub struct Element(String);

impl Browser {
    /// Start `chromedriver` on a free loopback port and a headless Chromium of `width`×`height`
    /// saving downloads in `downloads`. Panics naming the Debian packages when they are missing.
    pub fn start(downloads: &Path, width: u32, height: u32) -> Browser {
        for tool in [CHROMIUM, CHROMEDRIVER] {
            assert!(
                Path::new(tool).exists(),
                "{tool} is missing: the browser tests need the Debian packages {PACKAGES} (tests/require-browser.sh installs them as root)"
            );
        }
        let port = free_port();
        let driver = Running(
            Command::new(CHROMEDRIVER)
                .arg(format!("--port={port}"))
                .arg("--allowed-ips=127.0.0.1")
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .expect("start chromedriver"),
        );
        let url = format!("http://127.0.0.1:{port}");
        let started = Instant::now();
        while ureq::get(&format!("{url}/status")).call().is_err() {
            assert!(started.elapsed() < Duration::from_secs(20), "chromedriver did not answer on {url}");
            std::thread::sleep(Duration::from_millis(50));
        }
        let capabilities = json!({"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {
                "binary": CHROMIUM,
                "args": [
                    "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                    "--no-first-run", "--disable-extensions", "--disable-background-networking",
                    "--disable-component-update", "--disable-sync", "--metrics-recording-only",
                    format!("--window-size={width},{height}"),
                ],
                "prefs": {
                    "download.default_directory": downloads.to_str().expect("a UTF-8 path"),
                    "download.prompt_for_download": false,
                },
            },
        }}});
        let answer = post(&format!("{url}/session"), &capabilities);
        let session = answer["sessionId"].as_str().unwrap_or_else(|| panic!("no session: {answer}")).to_string();
        Browser {
            url: format!("{url}/session/{session}"),
            session,
            downloads: downloads.to_path_buf(),
            _driver: driver,
        }
    }

    fn command(&self, path: &str, body: &Value) -> Value {
        post(&format!("{}{path}", self.url), body)
    }

    fn get(&self, path: &str) -> Value {
        let response = ureq::get(&format!("{}{path}", self.url)).call();
        value_of(response, path)
    }

    /// Open `url`.
    pub fn open(&self, url: &str) {
        self.command("/url", &json!({ "url": url }));
    }

    /// The first element matching `css`, waited for up to `limit`.
    pub fn wait_for(&self, css: &str, limit: Duration) -> Element {
        let started = Instant::now();
        loop {
            let found = ureq::post(&format!("{}/element", self.url))
                .send_json(json!({"using": "css selector", "value": css}))
                .ok()
                .and_then(|r| r.into_json::<Value>().ok());
            if let Some(id) = found.as_ref().and_then(|v| v["value"][ELEMENT].as_str()) {
                return Element(id.to_string());
            }
            assert!(started.elapsed() < limit, "no element {css:?} after {limit:?} (session {})", self.session);
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// The first element matching `css`, waited for up to 10 s.
    pub fn find(&self, css: &str) -> Element {
        self.wait_for(css, Duration::from_secs(10))
    }

    /// Click the element matching `css`, found again if the page replaced it meanwhile.
    pub fn click_on(&self, css: &str) {
        let started = Instant::now();
        loop {
            let element = self.find(css);
            let clicked = ureq::post(&format!("{}/element/{}/click", self.url, element.0)).send_json(json!({}));
            match clicked {
                Ok(_) => return,
                Err(ureq::Error::Status(404, response)) if started.elapsed() < Duration::from_secs(10) => {
                    let answer = response.into_string().unwrap_or_default();
                    assert!(answer.contains("stale element reference"), "WebDriver click {css}: {answer}");
                }
                Err(e) => panic!("WebDriver click {css}: {e}"),
            }
        }
    }

    /// Replace `element`'s text with `text`.
    pub fn type_into(&self, element: &Element, text: &str) {
        self.command(&format!("/element/{}/clear", element.0), &json!({}));
        self.send_keys(element, text);
    }

    /// Type `text` into `element` (for a file input: the path of the file to choose).
    pub fn send_keys(&self, element: &Element, text: &str) {
        self.command(&format!("/element/{}/value", element.0), &json!({ "text": text }));
    }

    /// Run `script` (a function body; `arguments` holds `args`) in the page and return its value.
    pub fn script(&self, script: &str, args: &[Value]) -> Value {
        self.command("/execute/sync", &json!({ "script": script, "args": args }))
    }

    /// Wait until `script` returns a true value, up to `limit`; returns that value.
    pub fn until(&self, what: &str, script: &str, limit: Duration) -> Value {
        let started = Instant::now();
        loop {
            let value = self.script(script, &[]);
            if !(value.is_null() || value == json!(false) || value == json!(0) || value == json!("")) {
                return value;
            }
            assert!(started.elapsed() < limit, "{what}: not after {limit:?}");
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Set the browser window's size.
    pub fn resize(&self, width: u32, height: u32) {
        self.command("/window/rect", &json!({ "width": width, "height": height }));
    }

    /// A PNG of the viewport, written to `path`.
    pub fn screenshot(&self, path: &Path) {
        use base64::Engine;
        let encoded = self.get("/screenshot");
        let png = base64::engine::general_purpose::STANDARD
            .decode(encoded.as_str().expect("a base64 screenshot"))
            .expect("the screenshot decodes");
        std::fs::write(path, png).expect("write the screenshot");
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = ureq::delete(&self.url).call();
    }
}

fn post(url: &str, body: &Value) -> Value {
    value_of(ureq::post(url).send_json(body.clone()), url)
}

/// The `value` of a WebDriver answer; panics with the driver's error.
fn value_of(response: Result<ureq::Response, ureq::Error>, what: &str) -> Value {
    match response {
        Ok(response) => response.into_json::<Value>().expect("WebDriver answers JSON")["value"].take(),
        Err(ureq::Error::Status(code, response)) => {
            panic!("WebDriver {what}: {code}: {}", response.into_string().unwrap_or_default())
        }
        Err(e) => panic!("WebDriver {what}: {e}"),
    }
}
