//! ReID speed: feature maps of 1, 4 and 8 patches through the frame path's
//! ONNX Runtime engine (the export's graph with the libtorch weights folded
//! in), through the native libtorch OSNet (fp32 NHWC and NCHW, bf16), and through PyTorch eager with torchreid's own definition as the
//! peer; plus the ridge classifier's fit and predict.

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};
use std::time::Instant;

use anyhow::Context;
use rpf_reid::model::{Architecture, Extractor};
use rpf_reid::ridge::Ridge;

use super::median;

#[derive(Debug, Clone, clap::Args)]
pub struct ReidBenchArgs {
    #[arg(long, default_value = "../shared/models")]
    pub models: PathBuf,
    /// Threads for libtorch, ONNX Runtime and the PyTorch peer alike.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    #[arg(long, default_value_t = 20)]
    pub repeats: usize,
    /// Skip the PyTorch peer (it downloads torchreid 0.2.5's sdist from PyPI once).
    #[arg(long)]
    pub no_peer: bool,
    #[arg(long)]
    pub json: bool,
    /// Where the sample outbox's journal is written for its benchmark (reid's
    /// state directory lives on this machine's disk too).
    #[arg(long, default_value = ".rpf/bench")]
    pub journal_dir: PathBuf,
}

const BATCHES: [i64; 3] = [1, 4, 8];

fn time_ms(repeats: usize, mut f: impl FnMut()) -> f64 {
    f();
    median(
        (0..repeats)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect(),
    )
}

/// torchreid's osnet.py from its PyPI sdist, downloaded into the cache once.
pub(crate) fn peer_osnet() -> anyhow::Result<PathBuf> {
    let dir = std::env::var_os("HOME").map(PathBuf::from).context("HOME")?.join(".cache/rpf/peer");
    let file = dir.join("torchreid-0.2.5/torchreid/reid/models/osnet.py");
    if file.is_file() {
        return Ok(file);
    }
    std::fs::create_dir_all(&dir)?;
    let python = Path::new(".rpf/venv/bin/python");
    let ok = Command::new(python)
        .args(["-m", "pip", "download", "-q", "--no-deps", "torchreid==0.2.5", "-d"])
        .arg(&dir)
        .status()
        .context("running pip from .rpf/venv (scripts/setup.sh makes it)")?
        .success();
    anyhow::ensure!(ok, "pip could not download torchreid==0.2.5");
    let ok = Command::new("tar").arg("xzf").arg(dir.join("torchreid-0.2.5.tar.gz")).arg("-C").arg(&dir).status()?.success();
    anyhow::ensure!(ok && file.is_file(), "unpacking torchreid-0.2.5.tar.gz did not give {}", file.display());
    Ok(file)
}

fn peer(threads: usize, repeats: usize) -> anyhow::Result<serde_json::Value> {
    let osnet = peer_osnet()?;
    let out = Command::new(".rpf/venv/bin/python")
        .arg("scripts/peer/torch_osnet.py")
        .arg("--osnet")
        .arg(&osnet)
        .args(["--threads", &threads.to_string(), "--repeats", &repeats.to_string()])
        .output()
        .context("running the PyTorch peer")?;
    anyhow::ensure!(out.status.success(), "PyTorch peer failed: {}", String::from_utf8_lossy(&out.stderr));
    Ok(serde_json::from_slice(&out.stdout)?)
}

pub fn run(args: ReidBenchArgs) -> anyhow::Result<ExitCode> {
    tch::set_num_threads(args.threads as i32);
    let mut e = Extractor::new(Architecture::OsNetX0_25, tch::Device::Cpu);
    e.load(&args.models.join("osnet_x0_25_market1501.safetensors"))?;
    // The frame path's layout: channels-last weights and input.
    let mut e_nhwc = Extractor::new(Architecture::OsNetX0_25, tch::Device::Cpu);
    e_nhwc.load(&args.models.join("osnet_x0_25_market1501.safetensors"))?;
    e_nhwc.use_channels_last();
    // The frame path: the export's graph with these weights folded in.
    let mut ort = rpf_reid::model::onnx_frame_path::OnnxFramePath::build(&args.models.join("osnet_x0_25_market1501_featuremap.onnx"), &e, args.threads)?;
    let mut rows = Vec::new();
    for b in BATCHES {
        let x = tch::Tensor::randn([b, 3, 256, 128], (tch::Kind::Float, tch::Device::Cpu));
        let fp32 = time_ms(args.repeats, || {
            let _ = tch::no_grad(|| e.featuremap(&x, false));
        });
        let xl = rpf_reid::model::channels_last(&x);
        let fp32_nhwc = time_ms(args.repeats, || {
            let _ = tch::no_grad(|| e_nhwc.featuremap(&xl, false));
        });
        let onnx = time_ms(args.repeats, || {
            let _ = ort.featuremap(&x).expect("ort run");
        });
        rows.push((b, fp32, fp32_nhwc, onnx));
    }
    // bf16: the same weights cast, for CPUs with bf16 matrix units.
    let mut e16 = Extractor::new(Architecture::OsNetX0_25, tch::Device::Cpu);
    e16.load(&args.models.join("osnet_x0_25_market1501.safetensors"))?;
    e16.vs.bfloat16();
    let bf16: Vec<f64> = BATCHES
        .iter()
        .map(|b| {
            let x = tch::Tensor::randn([*b, 3, 256, 128], (tch::Kind::BFloat16, tch::Device::Cpu));
            time_ms(args.repeats, || {
                let _ = tch::no_grad(|| e16.featuremap(&x, false));
            })
        })
        .collect();
    // Ridge: |S| = 64 samples of 128-d part features.
    let mut seed = 1u64;
    let mut next = || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
        (seed >> 40) as f32 / (1u64 << 24) as f32
    };
    let samples: Vec<Vec<f32>> = (0..64).map(|_| (0..128).map(|_| next()).collect()).collect();
    let refs: Vec<&[f32]> = samples.iter().map(|s| s.as_slice()).collect();
    let y: Vec<f64> = (0..64).map(|i| (i % 2) as f64).collect();
    let fit_us = time_ms(args.repeats, || {
        std::hint::black_box(Ridge::fit(&refs, &y, 1.0).expect("fit"));
    }) * 1e3;
    let r = Ridge::fit(&refs, &y, 1.0)?;
    let predict_us = time_ms(args.repeats, || {
        for s in &refs {
            std::hint::black_box(r.predict(s));
        }
    }) * 1e3
        / refs.len() as f64;
    // Adopting a trainer weight version, as the deployed reid does it off the frame path:
    // the new weights written into the export's bytes, a new session from them, and the
    // memory's features extracted again (|S| = 64 patches, in reid's batches).
    let featuremap = args.models.join("osnet_x0_25_market1501_featuremap.onnx");
    let graph = rpf_reid::model::onnx_frame_path::read_graph(&featuremap)?;
    let adopt_repeats = args.repeats.clamp(1, 5);
    let patch_ms = time_ms(adopt_repeats, || {
        std::hint::black_box(rpf_reid::model::onnx_frame_path::patched_model(&featuremap, &graph, &e).expect("patched model"));
    });
    let bytes = rpf_reid::model::onnx_frame_path::patched_model(&featuremap, &graph, &e)?;
    let session_ms = time_ms(adopt_repeats, || {
        std::hint::black_box(rpf_reid::model::onnx_frame_path::OnnxFramePath::from_bytes(&featuremap, &bytes, args.threads).expect("session"));
    });
    let batch = rpf_reid::target_reid::REFRESH_BATCH;
    let xb = tch::Tensor::randn([batch as i64, 3, 256, 128], (tch::Kind::Float, tch::Device::Cpu));
    let memory_ms = 64usize.div_ceil(batch) as f64
        * time_ms(adopt_repeats, || {
            let _ = ort.featuremap(&xb).expect("ort run");
        });
    // The same where the frame path is cut before conv3 (reid's default), made as reid makes
    // it (`target_reid::CutPath`): the head, whose output gives the boundary's dims, then per
    // version the tail cut out, its session, and the memory's tails on cached heads.
    use rpf_reid::model::onnx_frame_path::{split_model, OnnxFramePath};
    let stage = rpf_reid::target_reid::CUT_STAGE;
    let probe = split_model(&featuremap, &bytes, stage, None)?;
    let mut head = OnnxFramePath::part_from_bytes(&featuremap, &probe.head, args.threads, "images")?;
    let heads = head.featuremap(&xb)?;
    let dims = heads.size()[1..].to_vec();
    let split_ms = time_ms(adopt_repeats, || {
        std::hint::black_box(split_model(&featuremap, &bytes, stage, Some(&dims)).expect("split"));
    });
    let split = split_model(&featuremap, &bytes, stage, Some(&dims))?;
    let tail_session_ms = time_ms(adopt_repeats, || {
        std::hint::black_box(OnnxFramePath::part_from_bytes(&featuremap, &split.tail, args.threads, &split.boundary).expect("tail session"));
    });
    let mut tail = OnnxFramePath::part_from_bytes(&featuremap, &split.tail, args.threads, &split.boundary)?;
    let head_ms = time_ms(adopt_repeats, || {
        let _ = head.featuremap(&xb).expect("head run");
    }) / batch as f64;
    let tails_ms = 64usize.div_ceil(batch) as f64
        * time_ms(adopt_repeats, || {
            let _ = tail.featuremap(&heads).expect("tail run");
        });
    let journal = outbox_journal_us(&args.journal_dir, args.repeats.max(20))?;
    let peer = if args.no_peer { None } else { Some(peer(args.threads, args.repeats)) };

    println!("OSNet x0_25 feature maps at 256×128, {} threads, median of {} runs (ms per batch)", args.threads, args.repeats);
    println!("{:<6} {:>12} {:>16} {:>12} {:>12} {:>14}", "BATCH", "tch fp32", "tch fp32 NHWC", "tch bf16", "onnxruntime", "PyTorch eager");
    let peer_ms = |b: i64| peer.as_ref().and_then(|p| p.as_ref().ok()).and_then(|v| v[format!("b{b}")].as_f64());
    for (i, (b, fp32, nhwc, onnx)) in rows.iter().enumerate() {
        let p = peer_ms(*b).map_or("-".to_string(), |v| format!("{v:.1}"));
        println!("{b:<6} {fp32:>12.1} {nhwc:>16.1} {:>12.1} {onnx:>12.1} {p:>14}", bf16[i]);
    }
    println!("the reid frame path uses onnxruntime ([reid] engine); libtorch NHWC is its fallback (channels-last weights and input)");
    if let Some(Err(e)) = &peer {
        println!("PyTorch peer not measured: {e:#}");
    }
    println!("ridge fit (64 × 128) {fit_us:.0} µs, predict {predict_us:.2} µs per sample");
    println!(
        "adopting a weight version, whole graph: weights into the export {patch_ms:.1} ms, new ONNX Runtime session {session_ms:.1} ms, 64 memory patches extracted again {memory_ms:.1} ms"
    );
    println!(
        "adopting a weight version, cut before {stage} (reid's default): the tail cut out {split_ms:.1} ms, its session {tail_session_ms:.1} ms, 64 memory tails on cached heads {tails_ms:.1} ms; a head, once per sample, {head_ms:.2} ms"
    );
    println!("sample outbox, a learning frame's message of n 256×128 patches (µs, median; the push is on reid's frame path):");
    for j in &journal {
        println!(
            "  n = {}: push {:.0} in memory, {:.0} journaled ({:.0} MB/s of patches to {}); acknowledgement {:.0} in memory, {:.0} journaled (rewrite included)",
            j.samples,
            j.push_memory_us,
            j.push_journaled_us,
            j.bytes as f64 / j.push_journaled_us,
            args.journal_dir.display(),
            j.ack_memory_us,
            j.ack_journaled_us
        );
    }
    if args.json {
        let v = serde_json::json!({
            "journal": journal.iter().map(|j| serde_json::json!({
                "samples": j.samples, "bytes": j.bytes, "push_memory_us": j.push_memory_us, "push_journaled_us": j.push_journaled_us,
                "ack_memory_us": j.ack_memory_us, "ack_journaled_us": j.ack_journaled_us,
            })).collect::<Vec<_>>(),
            "extract_ms_b1": rows[0].3, "extract_ms_b4": rows[1].3, "extract_ms_b8": rows[2].3,
            "extract_libtorch_ms_b1": rows[0].2, "extract_libtorch_ms_b4": rows[1].2, "extract_libtorch_ms_b8": rows[2].2,
            "extract_nchw_ms_b1": rows[0].1, "extract_nchw_ms_b4": rows[1].1, "extract_nchw_ms_b8": rows[2].1,
            "extract_bf16_ms_b1": bf16[0], "extract_bf16_ms_b4": bf16[1], "extract_bf16_ms_b8": bf16[2],
            "onnxruntime_ms_b1": rows[0].3, "onnxruntime_ms_b4": rows[1].3, "onnxruntime_ms_b8": rows[2].3,
            "peer_torch_ms_b1": peer_ms(1), "peer_torch_ms_b4": peer_ms(4), "peer_torch_ms_b8": peer_ms(8),
            "ridge_fit_us": fit_us, "ridge_predict_us": predict_us, "threads": args.threads,
            "adopt_patch_ms": patch_ms, "adopt_session_ms": session_ms, "adopt_memory_ms": memory_ms,
            "adopt_cut_split_ms": split_ms, "adopt_cut_session_ms": tail_session_ms, "adopt_cut_memory_ms": tails_ms, "head_ms_per_patch": head_ms,
        });
        println!("{v}");
    }
    Ok(ExitCode::SUCCESS)
}

/// What the outbox journal costs per learning frame (issue #17).
struct JournalCost {
    samples: usize,
    bytes: u64,
    push_memory_us: f64,
    push_journaled_us: f64,
    ack_memory_us: f64,
    ack_journaled_us: f64,
}

/// Push and acknowledgement of a learning frame's samples message through reid's
/// own outbox, without and with its journal, as the service does them: each
/// message acknowledged before the next (a reachable trainer).
fn outbox_journal_us(dir: &Path, messages: usize) -> anyhow::Result<Vec<JournalCost>> {
    use rpf_proto::{Patch, SampleLabel, TrainingSample, TrainingSamples};
    use rpf_reid::outbox_journal::OutboxJournal;
    use rpf_reid::sample_outbox::SampleOutbox;
    let dir = dir.join(format!("outbox-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut seed = 7u64;
    let mut patch = || Patch {
        width: 128,
        height: 256,
        rgb: (0..128 * 256 * 3)
            .map(|_| {
                seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
                (seed >> 56) as u8
            })
            .collect(),
    };
    let mut out = Vec::new();
    for n in [1usize, 4, 8] {
        let msg = TrainingSamples {
            frame_seq: 1,
            samples: (0..n)
                .map(|i| TrainingSample {
                    sample_id: i as u64,
                    frame_seq: 1,
                    track_id: i as u64,
                    label: if i == 0 { SampleLabel::Target } else { SampleLabel::Other },
                    orientation: rpf_proto::Orientation::Front,
                    parts: rpf_proto::BodyParts::default(),
                    patch: patch(),
                })
                .collect(),
            ..Default::default()
        };
        let run = |journaled: bool| -> anyhow::Result<(f64, f64)> {
            let mut outbox = SampleOutbox::new(256, std::time::Duration::from_secs(2));
            let _ = std::fs::remove_file(OutboxJournal::path_in(&dir));
            if journaled {
                outbox.attach_journal(OutboxJournal::create(&dir, 1, 1, None, &[])?);
            }
            let (mut push, mut ack) = (Vec::new(), Vec::new());
            for _ in 0..messages {
                let t = Instant::now();
                outbox.push(msg.clone());
                push.push(t.elapsed().as_secs_f64() * 1e6);
                let seq = outbox.next_seq() - 1;
                let t = Instant::now();
                outbox.ack(seq, Instant::now());
                ack.push(t.elapsed().as_secs_f64() * 1e6);
            }
            Ok((median(push), median(ack)))
        };
        let (push_memory_us, ack_memory_us) = run(false)?;
        let (push_journaled_us, ack_journaled_us) = run(true)?;
        let bytes = msg.samples.iter().map(|s| s.patch.rgb.len() as u64).sum();
        out.push(JournalCost { samples: n, bytes, push_memory_us, push_journaled_us, ack_memory_us, ack_journaled_us });
    }
    std::fs::remove_dir_all(&dir).ok();
    Ok(out)
}
