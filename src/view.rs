//! `rpf view`: a live web page of what the robot sees and decides.
//!
//! A zenoh client that subscribes like `rpf monitor` (camera frames, tracks,
//! target states, trainer status, liveliness and each service's stats), and a
//! small HTTP server (localhost by default) with two routes: `/`, the page
//! (`src/view/index.html`), and `/events`, a Server-Sent Events stream of JSON
//! events. The view adds no work to the frame path: it is one more
//! subscriber, and only the newest frame is kept for each browser (a slow
//! browser skips frames, it never holds the camera back). What the view may
//! read is the router's ACL's decision (`--zenoh-user monitor` on a robot).

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use base64::Engine;
use rpf_evaluation::frame_state::FrameState;
use rpf_proto::pubsub::{Delivery, Subscriber};
use rpf_proto::session::ZenohArgs;
use rpf_proto::topics::{FRAMES, TARGET, TRACKS, TRAINER_STATUS};
use rpf_proto::{Keys, PixelEncoding};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::sync::{broadcast, watch};

#[derive(Debug, Clone, clap::Args)]
pub struct ViewArgs {
    #[arg(long, default_value = "robot")]
    pub robot: String,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// Address the page is served on (localhost by default: the page shows the camera).
    #[arg(long, default_value = "127.0.0.1:8470")]
    pub bind: SocketAddr,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
}

const PAGE: &str = include_str!("view/index.html");

/// The newest frame as an event, and every other event in order.
#[derive(Clone)]
struct Feed {
    frame: watch::Receiver<Option<Arc<str>>>,
    events: broadcast::Sender<Arc<str>>,
    /// The latest event of each kind but frames, for a browser that connects late.
    latest: Arc<std::sync::Mutex<VecDeque<Arc<str>>>>,
}

fn event(kind: &str, data: &serde_json::Value) -> Arc<str> {
    format!("event: {kind}\ndata: {data}\n\n").into()
}

/// The frame as JPEG (passed through when the camera sends JPEG), base64 for the page.
fn frame_event(header: &rpf_proto::Header, f: &rpf_proto::Frame) -> anyhow::Result<Arc<str>> {
    let jpeg = match f.encoding {
        PixelEncoding::Jpeg => f.data.clone(),
        PixelEncoding::Rgb8 => {
            let rgb = rpf_camera::encoding::frame_rgb(f).with_context(|| format!("frame {}", f.seq))?;
            let mut out = Vec::new();
            jpeg_encoder::Encoder::new(&mut out, 80).encode(&rgb, f.width as u16, f.height as u16, jpeg_encoder::ColorType::Rgb)?;
            out
        }
    };
    let b64 = base64::engine::general_purpose::STANDARD.encode(&jpeg);
    Ok(event("frame", &serde_json::json!({ "seq": f.seq, "capture_ns": header.capture_ns, "width": f.width, "height": f.height, "jpeg": b64 })))
}

fn state_colour(state: FrameState) -> String {
    let c = rpf_evaluation::plots::STATE_COLOURS.iter().find(|(s, _)| *s == state).map_or((128, 128, 128), |(_, c)| (c.0, c.1, c.2));
    format!("#{:02x}{:02x}{:02x}", c.0, c.1, c.2)
}

async fn feed(session: zenoh::Session, keys: Keys, stop: watch::Receiver<bool>) -> anyhow::Result<Feed> {
    let stats = rpf_proto::stats::StatsRegistry::new("view", 0);
    let frames = Subscriber::declare(&session, &keys, FRAMES, Delivery::KeepNewest(1), &stats).await?;
    let tracks = Subscriber::declare(&session, &keys, TRACKS, Delivery::All(256), &stats).await?;
    let targets = Subscriber::declare(&session, &keys, TARGET, Delivery::All(256), &stats).await?;
    let trainer = Subscriber::declare(&session, &keys, TRAINER_STATUS, Delivery::All(64), &stats).await?;
    let monitor = crate::monitor::Monitor::start(&session, keys.clone()).await?;
    let (frame_tx, frame_rx) = watch::channel(None);
    let (events, _) = broadcast::channel(1024);
    let latest: Arc<std::sync::Mutex<VecDeque<Arc<str>>>> = Arc::default();
    let out = Feed { frame: frame_rx, events: events.clone(), latest: latest.clone() };
    let send = move |kind: &'static str, e: Arc<str>| {
        let mut l = latest.lock().expect("latest lock");
        l.retain(|x| !x.starts_with(&format!("event: {kind}\n")));
        l.push_back(e.clone());
        let _ = events.send(e);
    };
    tokio::spawn(async move {
        let mut stop = stop;
        let mut tick = tokio::time::interval(Duration::from_secs(1));
        loop {
            tokio::select! {
                _ = stop.changed() => break,
                m = frames.recv() => {
                    let Ok(m) = m else { break };
                    match frame_event(&m.header, &m.msg) {
                        Ok(e) => { let _ = frame_tx.send(Some(e)); }
                        Err(e) => tracing::warn!(error = %e, "frame not shown"),
                    }
                }
                m = tracks.recv() => {
                    let Ok(m) = m else { break };
                    let t: Vec<_> = m.msg.tracks.iter().map(|t| serde_json::json!({ "id": t.id, "bbox": t.bbox })).collect();
                    send("tracks", event("tracks", &serde_json::json!({ "frame_seq": m.msg.frame_seq, "tracks": t })));
                }
                m = targets.recv() => {
                    let Ok(m) = m else { break };
                    let t = &m.msg;
                    let state = FrameState::from(t.state);
                    let scores: Vec<_> = t.scores.iter().map(|s| serde_json::json!({ "track_id": s.track_id, "score": s.score })).collect();
                    send("target", event("target", &serde_json::json!({
                        "frame_seq": t.frame_seq, "capture_ns": m.header.capture_ns, "colour": state_colour(state), "state": state,
                        "target_id": t.target_id, "bbox": t.bbox, "confidence": t.confidence, "weights_version": t.weights_version,
                        "carried": t.carried, "decision": t.decision, "scores": scores,
                    })));
                }
                m = trainer.recv() => {
                    let Ok(m) = m else { break };
                    let s = &m.msg;
                    send("trainer", event("trainer", &serde_json::json!({
                        "weights_version": s.weights_version, "steps": s.steps, "steps_per_s": s.steps_per_s, "device": s.device,
                    })));
                }
                _ = tick.tick() => {
                    let snap = monitor.snapshot(&session).await;
                    send("services", event("services", &serde_json::to_value(&snap).unwrap_or_default()));
                }
            }
        }
        drop(monitor);
        let _ = session.close().await;
    });
    Ok(out)
}

/// One browser connection: the page, or the event stream until it goes away.
async fn serve(mut socket: tokio::net::TcpStream, feed: Feed) -> std::io::Result<()> {
    let mut request = Vec::new();
    let mut buf = [0u8; 2048];
    while !request.windows(4).any(|w| w == b"\r\n\r\n") {
        let n = socket.read(&mut buf).await?;
        if n == 0 || request.len() > 16 * 1024 {
            return Ok(());
        }
        request.extend_from_slice(&buf[..n]);
    }
    let line = String::from_utf8_lossy(&request);
    let mut parts = line.split_whitespace();
    let (method, path) = (parts.next().unwrap_or(""), parts.next().unwrap_or(""));
    match (method, path.split('?').next().unwrap_or("")) {
        ("GET", "/") | ("GET", "/index.html") => {
            let head = format!(
                "HTTP/1.1 200 OK\r\nContent-Type: text/html; charset=utf-8\r\nContent-Length: {}\r\nCache-Control: no-store\r\nConnection: close\r\n\r\n",
                PAGE.len()
            );
            socket.write_all(head.as_bytes()).await?;
            socket.write_all(PAGE.as_bytes()).await?;
        }
        ("GET", "/events") => {
            socket.write_all(b"HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\nCache-Control: no-store\r\nConnection: keep-alive\r\n\r\n").await?;
            let mut frames = feed.frame.clone();
            let mut events = feed.events.subscribe();
            let backlog: Vec<Arc<str>> = feed.latest.lock().expect("latest lock").iter().cloned().collect();
            for e in backlog {
                socket.write_all(e.as_bytes()).await?;
            }
            loop {
                tokio::select! {
                    changed = frames.changed() => {
                        if changed.is_err() { break }
                        let e = frames.borrow_and_update().clone();
                        if let Some(e) = e {
                            socket.write_all(e.as_bytes()).await?;
                        }
                    }
                    e = events.recv() => match e {
                        Ok(e) => socket.write_all(e.as_bytes()).await?,
                        // A browser that fell behind skips what it missed.
                        Err(broadcast::error::RecvError::Lagged(_)) => {}
                        Err(broadcast::error::RecvError::Closed) => break,
                    },
                }
            }
        }
        _ => {
            socket.write_all(b"HTTP/1.1 404 Not Found\r\nContent-Length: 10\r\nConnection: close\r\n\r\nnot found\n").await?;
        }
    }
    Ok(())
}

pub async fn run(args: ViewArgs) -> anyhow::Result<ExitCode> {
    let keys = Keys::new(&args.robot)?;
    let listener = tokio::net::TcpListener::bind(args.bind).await.with_context(|| format!("serving the view on {}", args.bind))?;
    let session = args.zenoh.open().await?;
    let (stop_tx, stop_rx) = watch::channel(false);
    let feed = feed(session, keys, stop_rx).await?;
    eprintln!("view: robot {} on http://{}/", args.robot, listener.local_addr()?);
    let mut shutdown = rpf_runtime::Shutdown::install();
    let deadline = async {
        match args.duration {
            Some(s) => tokio::time::sleep(Duration::from_secs_f64(s.max(0.0))).await,
            None => std::future::pending().await,
        }
    };
    tokio::pin!(deadline);
    loop {
        tokio::select! {
            _ = shutdown.wait() => break,
            _ = &mut deadline => break,
            accepted = listener.accept() => {
                let (socket, peer) = accepted?;
                let feed = feed.clone();
                tokio::spawn(async move {
                    if let Err(e) = serve(socket, feed).await {
                        tracing::debug!(%peer, error = %e, "browser connection ended");
                    }
                });
            }
        }
    }
    let _ = stop_tx.send(true);
    tokio::time::sleep(Duration::from_millis(100)).await;
    Ok(ExitCode::SUCCESS)
}
