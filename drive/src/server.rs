//! The local web server: the page, the calibration page, and one WebSocket
//! per page. The first page that asks to drive is the driver; a second is
//! refused and told why (it still sees the road).

use crate::shared::{epoch_ms, InputKind, Shared};
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::response::{Html, IntoResponse};
use axum::routing::get;
use axum::Router;
use serde::Deserialize;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Instant;

const INDEX: &str = include_str!("../assets/index.html");
const CALIBRATE: &str = include_str!("../assets/calibrate.html");

/// A message from a page.
#[derive(Debug, Deserialize)]
#[serde(tag = "t", rename_all = "kebab-case")]
enum FromPage {
    /// Asks to drive.
    Drive,
    /// The input now (sent every 10 ms and on every change).
    Input {
        kind: String,
        #[serde(default)]
        left: bool,
        #[serde(default)]
        right: bool,
        #[serde(default)]
        axis: Option<f32>,
        #[serde(default)]
        axes: Option<u32>,
        #[serde(default)]
        id: Option<String>,
        seq: u64,
        ts: f64,
    },
    Start,
    Pause,
    Resume,
    Stop,
}

#[derive(Clone)]
struct App {
    shared: Arc<Shared>,
    next_id: Arc<AtomicU64>,
    hello: Arc<str>,
}

/// The router; `hello` is the first message every page gets (the
/// session's settings, JSON).
pub fn router(shared: Arc<Shared>, hello: &serde_json::Value) -> Router {
    let app = App { shared, next_id: Arc::new(AtomicU64::new(1)), hello: Arc::from(hello.to_string()) };
    Router::new()
        .route("/", get(|| async { Html(INDEX) }))
        .route("/calibrate", get(|| async { Html(CALIBRATE) }))
        .route("/ws", get(ws))
        .with_state(app)
}

async fn ws(upgrade: WebSocketUpgrade, State(app): State<App>) -> impl IntoResponse {
    upgrade.on_upgrade(move |socket| page(socket, app))
}

async fn send(socket: &mut WebSocket, v: &serde_json::Value) -> bool {
    socket.send(Message::text(v.to_string())).await.is_ok()
}

/// One page's connection, until it closes.
async fn page(mut socket: WebSocket, app: App) {
    let id = app.next_id.fetch_add(1, Ordering::Relaxed);
    let mut rx = app.shared.to_pages.subscribe();
    if socket.send(Message::text(app.hello.to_string())).await.is_err() {
        return;
    }
    let mut driving = false;
    loop {
        tokio::select! {
            msg = socket.recv() => {
                let Some(Ok(msg)) = msg else { break };
                let Message::Text(text) = msg else { continue };
                match serde_json::from_str::<FromPage>(text.as_str()) {
                    Ok(m) => {
                        if let Some(reply) = on_message(&app.shared, id, &mut driving, m) {
                            if !send(&mut socket, &reply).await {
                                break;
                            }
                        }
                    }
                    Err(e) => {
                        let v = serde_json::json!({"t": "error", "why": format!("message not understood: {e}")});
                        if !send(&mut socket, &v).await {
                            break;
                        }
                    }
                }
            }
            out = rx.recv() => match out {
                Ok(text) => {
                    if socket.send(Message::text(text.to_string())).await.is_err() {
                        break;
                    }
                }
                Err(tokio::sync::broadcast::error::RecvError::Lagged(n)) => {
                    let v = serde_json::json!({"t": "warning", "why": format!("the page fell {n} messages behind")});
                    if !send(&mut socket, &v).await {
                        break;
                    }
                }
                Err(tokio::sync::broadcast::error::RecvError::Closed) => break,
            }
        }
    }
    if driving {
        // The driver's page is gone: the input is stale from now on (the
        // switch's watchdog hands the vehicle to the agent), and another
        // page may drive from the next episode.
        if let Ok(mut d) = app.shared.driver.lock() {
            *d = None;
        }
        app.shared.with_input(|i| i.connected = false);
        app.shared.broadcast(&serde_json::json!({"t": "warning", "why": "the driver's page closed: the agent drives"}));
        eprintln!("drive: the driver's page closed (connection {id}); the agent has the vehicle");
    }
}

/// Handles one message; the reply to this page only, if any.
fn on_message(shared: &Shared, id: u64, driving: &mut bool, m: FromPage) -> Option<serde_json::Value> {
    match m {
        FromPage::Drive => {}
        // A page that does not drive: its input is not used (it was told).
        FromPage::Input { .. } if !*driving => return None,
        _ if !*driving => {
            return Some(serde_json::json!({"t": "refused", "why": "this page does not drive: another page does"}));
        }
        _ => {}
    }
    match m {
        FromPage::Drive => {
            let mut d = shared.driver.lock().ok()?;
            match *d {
                Some(other) if other != id => {
                    return Some(serde_json::json!({
                        "t": "refused",
                        "why": "another page drives already (one driver at a time); this one shows the road only"
                    }));
                }
                _ => {
                    *d = Some(id);
                    *driving = true;
                }
            }
            drop(d);
            shared.with_input(|i| {
                i.connected = true;
                i.received = Some(Instant::now());
            });
            Some(serde_json::json!({"t": "driving", "id": id}))
        }
        FromPage::Input { kind, left, right, axis, axes, id: device, seq, ts } => {
            let kind = match kind.as_str() {
                "keyboard" => InputKind::Keyboard,
                "gamepad" => {
                    if axes == Some(0) || axis.is_none_or(|a| !a.is_finite()) {
                        return Some(serde_json::json!({
                            "t": "warning",
                            "why": format!("gamepad {:?} has no usable axis: steer with the keys", device.unwrap_or_default())
                        }));
                    }
                    InputKind::Gamepad
                }
                other => {
                    return Some(serde_json::json!({"t": "warning", "why": format!("unknown input kind {other:?}")}))
                }
            };
            shared.with_input(|i| {
                i.connected = true;
                i.received = Some(Instant::now());
                i.kind = kind;
                i.left = left;
                i.right = right;
                i.axis = axis.unwrap_or(0.0);
                if let Some(d) = device {
                    i.device = d;
                }
                if seq > i.seq {
                    i.seq = seq;
                    // The page's clock is this machine's; a stamp from the
                    // future (another machine) is not a latency.
                    i.sent_ms = if ts <= epoch_ms() { ts } else { 0.0 };
                }
            });
            None
        }
        FromPage::Start => {
            shared.with_run(|r| {
                r.started = true;
                r.paused_at = None;
            });
            None
        }
        FromPage::Pause => {
            shared.with_run(|r| {
                if r.paused_at.is_none() {
                    r.paused_at = Some(Instant::now());
                }
            });
            shared.broadcast(&serde_json::json!({"t": "status", "state": "paused"}));
            None
        }
        FromPage::Resume => {
            shared.with_run(|r| r.paused_at = None);
            None
        }
        FromPage::Stop => {
            shared.with_run(|r| r.stop = true);
            None
        }
    }
}
