//! `hugdrl drive` with a person at the page, played by headless Chromium
//! through WebDriver (Debian's `chromium` and `chromium-driver`, which
//! `scripts/setup.sh` installs): the page draws the road, a second page is
//! refused, held keys and an injected gamepad take over and release as the
//! detector decides, and the recorded session re-drives step for step and
//! fine-tunes.

use fantoccini::actions::{InputSource, KeyAction, KeyActions};
use fantoccini::key::Key;
use fantoccini::{Client, ClientBuilder, Locator};
use firmware_core::wire::guidance::{Guidance, GuidanceRepr};
use serde_json::{json, Value};
use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{hugdrl, quick_policy, wait_within};

fn tmp(name: &str) -> PathBuf {
    hugdrl_sim::io::scratch_dir(&format!("drive-{name}")).expect("scratch dir")
}

/// A child started in a process group of its own, which is ended with
/// everything in it when dropped: a failed assertion leaves nothing behind,
/// chromedriver's browser included (it stays in chromedriver's group; killing
/// chromedriver alone left its renderers running, a core between them).
struct Reaped(Child);
impl Reaped {
    fn spawn(cmd: &mut Command) -> Self {
        Self(cmd.process_group(0).spawn().unwrap())
    }
}
impl Drop for Reaped {
    fn drop(&mut self) {
        // Only while the leader runs: its id is not reused until it is reaped.
        if let (Ok(None), Ok(pid)) = (self.0.try_wait(), i32::try_from(self.0.id())) {
            let _ = nix::sys::signal::killpg(nix::unistd::Pid::from_raw(pid), nix::sys::signal::Signal::SIGKILL);
        }
        let _ = self.0.wait();
    }
}

fn chromedriver() -> Option<PathBuf> {
    ["/usr/bin/chromedriver", "/usr/lib/chromium/chromedriver"].iter().map(PathBuf::from).find(|p| p.exists())
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

async fn state(c: &Client) -> Value {
    c.execute("return window.hugdrl;", vec![]).await.unwrap()
}

async fn wait_for(c: &Client, what: &str, timeout: Duration, ok: impl Fn(&Value) -> bool) -> Value {
    let t = Instant::now();
    loop {
        let s = state(c).await;
        if ok(&s) {
            return s;
        }
        assert!(t.elapsed() < timeout, "waited {timeout:?} for {what}; page state {s}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

fn events(s: &Value) -> Vec<String> {
    s["events"]
        .as_array()
        .map_or_else(Vec::new, |v| v.iter().filter_map(|e| e["event"].as_str().map(String::from)).collect())
}

/// The screenshot shows the road: much of it the road's grey, and the sky,
/// the grass and the cars in other colours (not a blank canvas).
fn shows_the_road(png_bytes: &[u8]) -> (f64, usize) {
    let decoder = png::Decoder::new(std::io::Cursor::new(png_bytes));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    let ch = info.color_type.samples();
    let px = &buf[..info.buffer_size()];
    let (mut grey, mut colours) = (0_usize, std::collections::HashSet::new());
    let n = px.len() / ch;
    for p in px.chunks(ch) {
        let (r, g, b) = (i32::from(p[0]), i32::from(p[1]), i32::from(p[2]));
        if (r - 0x50).abs() < 8 && (g - 0x52).abs() < 8 && (b - 0x56).abs() < 8 {
            grey += 1;
        }
        colours.insert((p[0] >> 4, p[1] >> 4, p[2] >> 4));
    }
    (grey as f64 / n as f64, colours.len())
}

/// (log time µs, I) of every GUIDANCE frame of a session log.
fn guidance(log: &str) -> Vec<(u64, bool)> {
    log.lines()
        .filter_map(|l| {
            let mut f = l.split_whitespace();
            let t = f.next()?.trim_matches(|c| c == '(' || c == ')');
            let (s, us) = t.split_once('.')?;
            let at = s.parse::<u64>().ok()? * 1_000_000 + us.parse::<u64>().ok()?;
            let (id, data) = f.nth(1)?.split_once('#')?;
            (id == "1A0").then_some(())?;
            let bytes: Vec<u8> =
                (0..data.len() / 2).filter_map(|i| u8::from_str_radix(&data[2 * i..2 * i + 2], 16).ok()).collect();
            let g = GuidanceRepr::parse(&Guidance::new_unchecked(&bytes[..])).ok()?;
            Some((at, g.intervention))
        })
        .collect()
}

#[test]
fn a_person_drives_in_the_browser_and_the_session_fine_tunes() {
    let Some(driver) = chromedriver() else {
        assert!(std::env::var_os("CI").is_none(), "chromedriver missing: scripts/setup.sh installs chromium-driver");
        eprintln!("skipped: no chromedriver (scripts/setup.sh installs chromium-driver)");
        return;
    };
    let dir = tmp("run");
    let (checkpoint, blob) = quick_policy(&dir.join("base"));
    let session = dir.join("session");

    // A port in use is named.
    let busy = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let out = hugdrl()
        .args(["drive", "--policy"])
        .arg(&blob)
        .args(["--port", &busy.local_addr().unwrap().port().to_string(), "--out"])
        .arg(dir.join("refused"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("--port") && err.contains("127.0.0.1"), "{err}");
    drop(busy);

    let mut drive = Reaped::spawn(
        hugdrl()
            .args(["drive", "--policy"])
            .arg(&blob)
            .args(["--port", "0", "--episodes", "2", "--countdown-s", "1", "--max-steps", "120", "--out"])
            .arg(&session)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped()),
    );
    let mut first = String::new();
    let mut stdout = BufReader::new(drive.0.stdout.take().unwrap());
    stdout.read_line(&mut first).unwrap();
    // The rest of its output, for the failure message.
    let printed = std::thread::spawn(move || {
        let mut rest = String::new();
        let _ = std::io::Read::read_to_string(&mut stdout, &mut rest);
        rest
    });
    let url = first.split_whitespace().find(|w| w.starts_with("http://")).expect("the page's address").to_string();

    let wd_port = free_port();
    let _wd = Reaped::spawn(Command::new(driver).arg(format!("--port={wd_port}")).stdout(Stdio::null()));
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let mut caps = serde_json::Map::new();
        caps.insert(
            "goog:chromeOptions".into(),
            json!({"args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--window-size=1280,720"]}),
        );
        let connector = hyper_util::client::legacy::connect::HttpConnector::new();
        let t = Instant::now();
        let c = loop {
            match ClientBuilder::new(connector.clone())
                .capabilities(caps.clone())
                .connect(&format!("http://127.0.0.1:{wd_port}"))
                .await
            {
                Ok(c) => break c,
                Err(e) => {
                    assert!(t.elapsed() < Duration::from_secs(30), "chromedriver: {e}");
                    tokio::time::sleep(Duration::from_millis(200)).await;
                }
            }
        };
        c.goto(&url).await.unwrap();
        wait_for(&c, "the page to drive and draw", Duration::from_secs(30), |s| {
            s["driving"] == true && s["frames"].as_u64() > Some(0) && s["drawn"].as_u64() > Some(5)
        })
        .await;

        // One driver at a time: a second tab is refused and says so.
        let main = c.window().await.unwrap();
        let tab = c.new_window(true).await.unwrap();
        c.switch_to_window(tab.handle).await.unwrap();
        c.goto(&url).await.unwrap();
        let s = wait_for(&c, "the second page's refusal", Duration::from_secs(20), |s| !s["refused"].is_null()).await;
        assert!(s["refused"].as_str().unwrap().contains("one driver at a time"), "{s}");
        c.close_window().await.unwrap();
        c.switch_to_window(main).await.unwrap();

        c.find(Locator::Id("start")).await.unwrap().click().await.unwrap();
        wait_for(&c, "the first episode", Duration::from_secs(20), |s| s["state"] == "driving").await;
        tokio::time::sleep(Duration::from_millis(500)).await;
        let shot = c.screenshot().await.unwrap();
        if let Some(d) = std::env::var_os("HUGDRL_SCREENSHOT_DIR") {
            std::fs::write(Path::new(&d).join("drive.png"), &shot).unwrap();
        }
        let (grey, colours) = shows_the_road(&shot);
        assert!(grey > 0.05 && colours > 20, "a blank view: road grey {grey:.3}, {colours} colours");

        // Episode 0: the left arrow held for 0.6 s takes over, letting go releases.
        let keys = KeyActions::new("keyboard".into())
            .then(KeyAction::Down { value: Key::Left.into() })
            .then(KeyAction::Pause { duration: Duration::from_millis(600) })
            .then(KeyAction::Up { value: Key::Left.into() });
        c.perform_actions(keys).await.unwrap();
        let s = wait_for(&c, "take-over and release by the keys", Duration::from_secs(10), |s| {
            let e = events(s);
            e.iter().any(|e| e == "take-over") && e.iter().any(|e| e == "release")
        })
        .await;
        assert_eq!(events(&s)[..2], ["take-over", "release"], "{s}");

        // Episode 1: a gamepad (injected into the page) turned left takes over.
        wait_for(&c, "the second episode", Duration::from_secs(20), |s| s["state"] == "driving" && s["episode"] == 1)
            .await;
        c.execute(
            "const pad = { id: 'Injected wheel', connected: true, axes: [0], buttons: [] };
             window.__pad = pad; navigator.getGamepads = () => [pad]; return true;",
            vec![],
        )
        .await
        .unwrap();
        tokio::time::sleep(Duration::from_millis(300)).await;
        c.execute("window.__pad.axes = [-0.15]; return true;", vec![]).await.unwrap();
        let s = wait_for(&c, "take-over by the gamepad", Duration::from_secs(10), |s| {
            s["events"].as_array().is_some_and(|e| e.iter().any(|e| e["event"] == "take-over" && e["episode"] == 1))
        })
        .await;
        assert_eq!(s["gamepad"], "Injected wheel", "{s}");
        // Forty small moves of the wheel, 30 ms apart: the latency figures.
        c.execute(
            "let k = 0; const iv = setInterval(() => {
               window.__pad.axes = [-0.15 + 0.01 * (k % 2)]; if (++k >= 40) clearInterval(iv); }, 30);
             return true;",
            vec![],
        )
        .await
        .unwrap();
        tokio::time::sleep(Duration::from_millis(1500)).await;
        // The gamepad comes back without axes: it cannot steer, and the one
        // that steered is lost, so the input is stale and the agent drives.
        c.execute(
            "const pad = { id: 'No axes', connected: true, axes: [], buttons: [] };
                   navigator.getGamepads = () => [pad]; return true;",
            vec![],
        )
        .await
        .unwrap();
        let s = wait_for(&c, "the steering time-out after the lost gamepad", Duration::from_secs(5), |s| {
            s["faults"].as_array().is_some_and(|f| f.iter().any(|f| f == "steering-timeout"))
                && s["authority"] == "agent"
        })
        .await;
        let warned = |what: &str| {
            s["warnings"].as_array().is_some_and(|w| w.iter().any(|w| w.as_str().is_some_and(|w| w.contains(what))))
        };
        assert!(warned("has no axes") && warned("gamepad was lost"), "{s}");
        let fps = s["fps"].as_f64().unwrap_or(0.0);
        eprintln!("page: {fps:.0} frames/s drawn, {} frames received", s["frames"]);
        let _ = c.close().await;
    });

    // The session ends by itself after its two episodes.
    let status = wait_within(&mut drive.0, Duration::from_secs(60), "hugdrl drive");
    let mut err = String::new();
    std::io::Read::read_to_string(&mut drive.0.stderr.take().unwrap(), &mut err).unwrap();
    let printed = printed.join().unwrap();
    assert!(status.success(), "hugdrl drive: {err}\n{printed}");
    assert!(printed.contains("episode 1:"), "{printed}");
    let manifest = std::fs::read_to_string(session.join("manifest.toml")).unwrap();
    assert!(
        manifest.contains("input = 'browser-gamepad \"Injected wheel\"'") || manifest.contains("Injected wheel"),
        "{manifest}"
    );
    let latency = std::fs::read_to_string(session.join("latency.toml")).unwrap();
    let changes: usize = latency.lines().find_map(|l| l.strip_prefix("changes = ")?.parse().ok()).unwrap_or(0);
    assert!(changes >= 30 && latency.contains("sample_p99_ms"), "{latency}");
    eprintln!("latency.toml:\n{latency}");

    // The log shows I = 1 and then I = 0 again in episode 0.
    let log = std::fs::read_to_string(session.join("session.log")).unwrap();
    let g = guidance(&log);
    let on = g.iter().position(|(_, i)| *i).expect("a take-over in the log");
    assert!(g[on..].iter().any(|(_, i)| !*i), "a release after it");

    // The session re-drives step for step from its own log, and fine-tunes.
    let again = dir.join("again");
    let st = hugdrl()
        .args(["session", "--human", "log", "--episodes", "2", "--max-steps", "120", "--seed", "1", "--policy"])
        .arg(&blob)
        .arg("--wheel-log")
        .arg(&session)
        .arg("--out")
        .arg(&again)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
    let hashes = |p: &Path| -> Vec<String> {
        let m = std::fs::read_to_string(p.join("manifest.toml")).unwrap();
        m.lines().filter(|l| l.starts_with("state_hashes")).map(String::from).collect()
    };
    assert_eq!(hashes(&session), hashes(&again), "the replay re-drives every step");
    let st = hugdrl()
        .args(["finetune", "--online-episodes", "1", "--eval-episodes", "1", "--checkpoint"])
        .arg(&checkpoint)
        .arg("--session")
        .arg(&session)
        .arg("--out")
        .arg(dir.join("finetune"))
        .env("RAYON_NUM_THREADS", "1")
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success(), "hugdrl finetune takes the drive");
    assert!(dir.join("finetune").join("policy.hgdl").exists());
}
