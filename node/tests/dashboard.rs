//! The dashboard in a real browser: two `swarm-node` processes mine and train; headless
//! Chromium, driven through chromedriver's WebDriver HTTP API, loads node 0's `/` and
//! waits until the page has redrawn with a higher tip than it first showed (live data,
//! no reload). Asserted: the success-rate chart holds at least as many points as
//! `/summaries` has blocks with a success rate up to the height the page shows; that
//! height lies between the `/status` heights read before and after, and the tip hash
//! shown names a block of the node at that height; the node's own rounds are plotted.
//! The page's screenshot goes to `SWARM_DASHBOARD_SCREENSHOT` (results/dashboard.png for
//! the repo) or the test's temp dir.
//!
//! Chromium and chromedriver are Debian's packages (`chromium`, `chromium-driver`;
//! scripts/test.sh installs them when it can). Without them the test says so and passes
//! unless `SWARM_REQUIRE_BROWSER` is set, as scripts/test.sh sets it once they are in.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use base64::Engine as _;
use serde_json::{Value, json};
use support::procs::{Proc, free_port};

const CHROMIUM: &str = "/usr/bin/chromium";
const CHROMEDRIVER: &str = "/usr/bin/chromedriver";

/// A chromedriver process, killed when dropped.
struct Driver {
    child: Child,
    url: String,
    agent: ureq::Agent,
}

impl Driver {
    fn start() -> Self {
        let port = free_port();
        let child = Command::new(CHROMEDRIVER)
            .arg(format!("--port={port}"))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("chromedriver starts");
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .timeout_global(Some(Duration::from_secs(60)))
            .http_status_as_error(false)
            .build()
            .into();
        let d = Self {
            child,
            url: format!("http://127.0.0.1:{port}"),
            agent,
        };
        let started = Instant::now();
        while d.call("GET", "/status", None).is_none() {
            assert!(
                started.elapsed() < Duration::from_secs(20),
                "chromedriver up"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
        d
    }

    /// One WebDriver command: its `value`, or `None` when the driver does not answer.
    fn call(&self, method: &str, path: &str, body: Option<Value>) -> Option<Value> {
        let url = format!("{}{path}", self.url);
        let resp = match (method, body) {
            ("GET", _) => self.agent.get(&url).call(),
            ("DELETE", _) => self.agent.delete(&url).call(),
            (_, b) => self
                .agent
                .post(&url)
                .header("Content-Type", "application/json")
                .send(b.unwrap_or_else(|| json!({})).to_string()),
        };
        let text = resp.ok()?.body_mut().read_to_string().ok()?;
        let v: Value = serde_json::from_str(&text).ok()?;
        v.get("value").cloned()
    }

    fn must(&self, method: &str, path: &str, body: Option<Value>) -> Value {
        let v = self
            .call(method, path, body)
            .unwrap_or_else(|| panic!("chromedriver answers {method} {path}"));
        assert!(
            v.get("error").is_none(),
            "{method} {path}: {}",
            v.get("message").unwrap_or(&v)
        );
        v
    }
}

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// What the page shows, read from its elements' data attributes.
#[derive(Debug, Default)]
struct Shown {
    polls: u64,
    first_height: u64,
    height: u64,
    tip: String,
    points: u64,
    own_points: u64,
}

const READ_PAGE: &str = "const d = document.body.dataset; \
    const c = document.getElementById('curve-success').dataset; \
    return [d.polls || '0', d.firstHeight || '0', document.getElementById('height').dataset.height || '0', \
            document.getElementById('tip').dataset.tip || '', c.points || '0', c.ownPoints || '0'];";

fn read_page(d: &Driver, session: &str) -> Shown {
    let v = d.must(
        "POST",
        &format!("/session/{session}/execute/sync"),
        Some(json!({"script": READ_PAGE, "args": []})),
    );
    let f: Vec<String> = serde_json::from_value(v).unwrap();
    let n = |i: usize| f[i].parse::<u64>().unwrap_or(0);
    Shown {
        polls: n(0),
        first_height: n(1),
        height: n(2),
        tip: f[3].clone(),
        points: n(4),
        own_points: n(5),
    }
}

fn browser_missing() -> Option<String> {
    [CHROMIUM, CHROMEDRIVER]
        .iter()
        .find(|p| !Path::new(p).exists())
        .map(|p| format!("{p} not found (Debian packages chromium and chromium-driver)"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dashboard_shows_the_live_chain_in_a_browser() {
    let test = "dashboard_shows_the_live_chain_in_a_browser";
    if support::skip(test, "SWARM_REQUIRE_BROWSER", browser_missing()) {
        return;
    }
    support::init_logs();
    let dir = tempfile::tempdir().unwrap();
    let genesis = support::write_genesis(dir.path(), &support::test_spec(0x1e10_0000));
    let ports = [free_port(), free_port()];
    let a = Proc::spawn("n0", &genesis, dir.path(), ports[0], &[], 1);
    let _b = Proc::spawn("n1", &genesis, dir.path(), ports[1], &ports[..1], 2);
    support::eventually(
        Duration::from_secs(90),
        "node 0 reaches height 10",
        || async { a.height().await.is_some_and(|h| h >= 10) },
    )
    .await;

    let client = a.client();
    let url = format!("http://{}/", a.rpc);
    let shot_path = std::env::var_os("SWARM_DASHBOARD_SCREENSHOT")
        .map_or_else(|| dir.path().join("dashboard.png"), Into::into);
    let profile = dir.path().join("chromium-profile");
    let (before, shown, after, shot) = tokio::task::spawn_blocking(move || {
        let d = Driver::start();
        let caps = json!({"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {
                "binary": CHROMIUM,
                "args": ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                         "--no-first-run", "--disable-background-networking",
                         "--disable-component-update", "--disable-sync",
                         "--hide-scrollbars", "--window-size=1280,1400",
                         format!("--user-data-dir={}", profile.display())]
            }
        }}});
        let s = d.must("POST", "/session", Some(caps));
        let session = s["sessionId"].as_str().expect("a session id").to_owned();
        let before = client.status().unwrap().chain.height;
        d.must(
            "POST",
            &format!("/session/{session}/url"),
            Some(json!({"url": url})),
        );
        // Live: the page redraws by itself with a tip above the one it first showed.
        let started = Instant::now();
        let shown = loop {
            let p = read_page(&d, &session);
            if p.polls >= 2 && p.height > p.first_height && p.points > 0 {
                break p;
            }
            assert!(
                started.elapsed() < Duration::from_secs(60),
                "the page never showed a newer tip: {p:?}"
            );
            std::thread::sleep(Duration::from_millis(300));
        };
        let after = client.status().unwrap().chain.height;
        let png = d.must("GET", &format!("/session/{session}/screenshot"), None);
        let png = base64::engine::general_purpose::STANDARD
            .decode(png.as_str().expect("base64 text"))
            .unwrap();
        d.must("DELETE", &format!("/session/{session}"), None);
        (before, shown, after, png)
    })
    .await
    .unwrap();
    eprintln!("status {before}..{after}, page {shown:?}");

    assert!(
        (before..=after).contains(&shown.height),
        "page height {} outside the /status heights {before}..={after}",
        shown.height
    );
    let c = a.client();
    let upto = shown.height;
    let summaries = support::rpc(&c, move |c| {
        let mut all = Vec::new();
        let mut from = 0;
        while from <= upto {
            let page = c.summaries(from, 500.min(upto + 1 - from)).unwrap();
            let Some(last) = page.last() else { break };
            from = last.height + 1;
            all.extend(page);
        }
        all
    })
    .await;
    // The tip shown is a block this node holds, at the height shown (by hash: it may
    // have been reorged away since, but never invented).
    let tip: swarm_chain::BlockHash = shown.tip.parse().expect("a block hash");
    let block = support::rpc(&c, move |c| c.block(swarm_api::BlockId::Hash(tip)))
        .await
        .expect("the tip shown is a block of the node");
    assert_eq!(
        block.header.height, shown.height,
        "the tip shown is at the height shown"
    );
    let with_success = summaries
        .iter()
        .filter(|s| s.height > 0 && s.success_rate.is_some())
        .count() as u64;
    assert!(
        with_success >= 5,
        "{with_success} blocks with a success rate"
    );
    assert!(
        shown.points >= with_success,
        "chart holds {} points, /summaries {with_success} blocks",
        shown.points
    );
    assert!(shown.own_points > 0, "the node's own rounds are plotted");
    assert!(shot.starts_with(b"\x89PNG"), "a PNG screenshot");
    std::fs::write(&shot_path, &shot).unwrap();
    eprintln!("screenshot: {}", shot_path.display());
}
