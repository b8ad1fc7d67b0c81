//! Frames through zenoh on loopback: a router, a publishing client and a
//! subscribing client in this process, the same path the camera's frames take.
//!
//! - throughput: frames published as fast as the subscriber takes them
//!   (blocking QoS, FIFO subscriber), frames/s from first put to last receipt;
//! - latency: frames paced at `--rate` Hz, capture stamp → decoded at the subscriber.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context;

use rpf_proto::pubsub::{Delivery, Publisher, Subscriber};
use rpf_proto::stats::{percentile, StatsRegistry};
use rpf_proto::topics::{Qos, FRAMES};
use rpf_proto::{Frame, Keys, PixelEncoding};

use super::{free_tcp_endpoint, median};

#[derive(Debug, Clone, clap::Args)]
pub struct TransportArgs {
    /// MOT folder whose 768×576 JPEG frames are sent.
    #[arg(long, default_value = "../shared/data/pets09_s2l1")]
    pub frames_from: PathBuf,
    /// Frames per throughput run.
    #[arg(long, default_value_t = 300)]
    pub frames: usize,
    /// Frames per latency run.
    #[arg(long, default_value_t = 100)]
    pub latency_frames: usize,
    /// Publishing rate of the latency runs.
    #[arg(long, default_value_t = 30.0)]
    pub rate: f64,
    /// Repeats of each run; medians are reported.
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
    /// A zenoh config key for the router and both clients, `KEY:VALUE` (repeatable),
    /// e.g. `transport/shared_memory/enabled:false` to measure without shared memory.
    #[arg(long = "zenoh-cfg", value_name = "KEY:VALUE")]
    pub zenoh_cfg: Vec<String>,
    #[arg(long)]
    pub json: bool,
}

fn load_frames(dir: &std::path::Path, n: usize) -> anyhow::Result<(Vec<Frame>, Vec<Frame>)> {
    let mut jpeg = Vec::new();
    let mut raw = Vec::new();
    for i in 1..=n {
        let path = dir.join("img1").join(format!("{i:06}.jpg"));
        let data = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
        let img = image::load_from_memory(&data).with_context(|| format!("decoding {}", path.display()))?.into_rgb8();
        let (w, h) = img.dimensions();
        let frame = |encoding, data| Frame { seq: 0, source_index: i as u64 - 1, source: dir.display().to_string(), width: w, height: h, encoding, data };
        jpeg.push(frame(PixelEncoding::Jpeg, data));
        raw.push(frame(PixelEncoding::Rgb8, img.into_raw()));
    }
    Ok((jpeg, raw))
}

struct Link {
    _router: zenoh::Session,
    publisher_session: zenoh::Session,
    subscriber_session: zenoh::Session,
    stats: std::sync::Arc<StatsRegistry>,
}

/// Fresh keys per run, so a run's publisher never matches the previous run's
/// subscriber while that one is still being undeclared.
fn run_keys() -> anyhow::Result<Keys> {
    static RUN: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    Ok(Keys::new(&format!("bench{}", RUN.fetch_add(1, std::sync::atomic::Ordering::Relaxed)))?)
}

async fn link(cfg: &[String]) -> anyhow::Result<Link> {
    let endpoint = free_tcp_endpoint()?;
    let mut router = rpf_proto::session::router_config(std::slice::from_ref(&endpoint), &[])?;
    rpf_proto::session::ZenohArgs { cfg: cfg.to_vec(), ..Default::default() }.apply_overrides(&mut router)?;
    let router = zenoh::open(router).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    let client = rpf_proto::session::ZenohArgs { cfg: cfg.to_vec(), ..rpf_proto::session::ZenohArgs::client_of(&endpoint) };
    Ok(Link { _router: router, publisher_session: client.open().await?, subscriber_session: client.open().await?, stats: StatsRegistry::new("bench", 1) })
}

/// Frames/s with the publisher blocking on a subscriber that takes everything.
async fn throughput(link: &Link, frames: &[Frame], n: usize) -> anyhow::Result<f64> {
    let keys = run_keys()?;
    let sub = Subscriber::declare(&link.subscriber_session, &keys, FRAMES, Delivery::All(16), &link.stats).await?;
    let publ = Publisher::declare_with_qos(&link.publisher_session, &keys, FRAMES, Qos::Reliable, &link.stats).await?;
    anyhow::ensure!(publ.wait_for_subscribers(Duration::from_secs(5)).await?, "subscriber never matched");
    let receiver = tokio::spawn(async move {
        let mut got = 0usize;
        while got < n {
            match sub.recv_timeout(Duration::from_secs(10)).await {
                Ok(Some(_)) => got += 1,
                _ => break,
            }
        }
        (got, Instant::now())
    });
    let start = Instant::now();
    for i in 0..n {
        let mut f = frames[i % frames.len()].clone();
        f.seq = i as u64;
        publ.put_with_seq(&f, i as u64, rpf_proto::now_ns()).await?;
    }
    let (got, end) = receiver.await?;
    anyhow::ensure!(got == n, "received {got} of {n} frames");
    Ok(n as f64 / end.duration_since(start).as_secs_f64())
}

/// Capture → decoded latencies (ms) of paced frames.
async fn latency(link: &Link, frames: &[Frame], n: usize, rate: f64) -> anyhow::Result<Vec<f64>> {
    let keys = run_keys()?;
    let sub = Subscriber::declare(&link.subscriber_session, &keys, FRAMES, Delivery::All(16), &link.stats).await?;
    let publ = Publisher::declare(&link.publisher_session, &keys, FRAMES, &link.stats).await?;
    anyhow::ensure!(publ.wait_for_subscribers(Duration::from_secs(5)).await?, "subscriber never matched");
    let receiver = tokio::spawn(async move {
        let mut lat = Vec::new();
        while lat.len() < n {
            match sub.recv_timeout(Duration::from_secs(2)).await {
                Ok(Some(r)) => lat.push(rpf_proto::now_ns().saturating_sub(r.header.capture_ns) as f64 / 1e6),
                _ => break,
            }
        }
        lat
    });
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / rate));
    for i in 0..n {
        tick.tick().await;
        let mut f = frames[i % frames.len()].clone();
        f.seq = i as u64;
        publ.put_with_seq(&f, i as u64, rpf_proto::now_ns()).await?;
    }
    Ok(receiver.await?)
}

/// The envelope alone, no zenoh: ms to encode and to decode one frame (medians).
fn codec(frames: &[Frame], n: usize) -> anyhow::Result<(f64, f64)> {
    let (mut enc, mut dec) = (Vec::new(), Vec::new());
    for i in 0..n {
        let t = Instant::now();
        let bytes = rpf_proto::envelope::encode(&frames[i % frames.len()], 1, i as u64, 0)?;
        enc.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        let (_, f): (_, Frame) = rpf_proto::envelope::decode(&bytes)?;
        dec.push(t.elapsed().as_secs_f64() * 1e3);
        std::hint::black_box(f);
    }
    Ok((median(enc), median(dec)))
}

pub async fn run(args: TransportArgs) -> anyhow::Result<ExitCode> {
    let (jpeg, raw) = load_frames(&args.frames_from, 50)?;
    let link = link(&args.zenoh_cfg).await?;
    let mut rows = Vec::new();
    for (name, frames) in [("raw", &raw), ("jpeg", &jpeg)] {
        let mut fps = Vec::new();
        let mut lat = Vec::new();
        for r in 0..args.repeats {
            eprintln!("[bench transport] {name}: run {}/{}", r + 1, args.repeats);
            fps.push(throughput(&link, frames, args.frames).await?);
            lat.extend(latency(&link, frames, args.latency_frames, args.rate).await?);
        }
        let bytes = frames.iter().map(|f| f.data.len()).sum::<usize>() as f64 / frames.len() as f64;
        let (enc, dec) = codec(frames, args.latency_frames)?;
        rows.push((name, median(fps), percentile(lat.clone(), 50.0), percentile(lat, 99.0), bytes, enc, dec));
    }
    println!("frames 768x576 through zenoh on loopback (router + 2 clients, one process), medians of {} runs", args.repeats);
    println!("{:<6} {:>12} {:>10} {:>14} {:>14} {:>14} {:>14}", "FORMAT", "FRAME BYTES", "FPS", "LAT p50 ms", "LAT p99 ms", "ENCODE ms", "DECODE ms");
    for (name, fps, p50, p99, bytes, enc, dec) in &rows {
        println!("{name:<6} {bytes:>12.0} {fps:>10.1} {p50:>14.3} {p99:>14.3} {enc:>14.3} {dec:>14.3}");
    }
    if args.json {
        let v = serde_json::json!({
            "raw_fps": rows[0].1, "raw_latency_ms_p50": rows[0].2, "raw_latency_ms_p99": rows[0].3, "raw_frame_bytes": rows[0].4,
            "jpeg_fps": rows[1].1, "jpeg_latency_ms_p50": rows[1].2, "jpeg_latency_ms_p99": rows[1].3, "jpeg_frame_bytes": rows[1].4,
            "raw_encode_ms": rows[0].5, "raw_decode_ms": rows[0].6, "jpeg_encode_ms": rows[1].5, "jpeg_decode_ms": rows[1].6,
            "zenoh_cfg": args.zenoh_cfg,
            "latency_rate_hz": args.rate, "repeats": args.repeats,
        });
        println!("{v}");
    }
    Ok(ExitCode::SUCCESS)
}
