//! The native libtorch OSNet against the reference ONNX exports, and ReID
//! quality on the real PETS09 ground-truth crops.

use std::path::{Path, PathBuf};

use rpf_reid::model::{preprocess, Architecture, Extractor};
use tch::{Device, Kind, Tensor};

fn shared() -> PathBuf {
    let p = std::env::var_os("RPF_SHARED").map(PathBuf::from).unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared"));
    assert!(p.join("models").is_dir(), "shared models not found at {}", p.display());
    p
}

/// Every crop under `reid_crops`, as (identity, 128×256 RGB).
fn crops() -> Vec<(u32, Vec<u8>)> {
    let dir = shared().join("data/pets09_s2l1/reid_crops");
    let mut ids: Vec<_> = std::fs::read_dir(&dir).unwrap().flatten().map(|e| e.path()).collect();
    ids.sort();
    let mut out = Vec::new();
    for id_dir in ids {
        let id: u32 = id_dir.file_name().unwrap().to_str().unwrap().parse().unwrap();
        let mut files: Vec<_> = std::fs::read_dir(&id_dir).unwrap().flatten().map(|e| e.path()).collect();
        files.sort();
        for f in files {
            let img = image::open(&f).unwrap().resize_exact(128, 256, image::imageops::FilterType::Triangle).into_rgb8();
            out.push((id, img.into_raw()));
        }
    }
    out
}

fn extractor() -> Extractor {
    let mut e = Extractor::new(Architecture::OsNetX0_25, Device::Cpu);
    e.load(&shared().join("models/osnet_x0_25_market1501.safetensors")).unwrap();
    e
}

/// Every tensor from conv3 on changed, as the trainer would change them (BN statistics included).
fn perturb_from_conv3(e: &Extractor, seed: i64) {
    tch::manual_seed(seed);
    tch::no_grad(|| {
        for name in e.variables_from("conv3") {
            let mut v = e.vs.variables()[&name].shallow_clone();
            let noise = v.randn_like() * 0.05 * v.abs().mean(Kind::Float);
            let _ = v.f_add_(&noise).unwrap();
            if name.ends_with("running_var") {
                let _ = v.f_abs_().unwrap();
            }
        }
    });
}

fn ort_run(model: &str, input: &[f32], batch: usize) -> Vec<f32> {
    let mut s = rpf_engines::onnx::load_session(&shared().join("models").join(model), 2).unwrap();
    let t = ort::value::Tensor::from_array(([batch, 3, 256, 128], input.to_vec())).unwrap();
    let out = s.run(ort::inputs!["images" => t]).unwrap();
    out[0].try_extract_tensor::<f32>().unwrap().1.to_vec()
}

#[test]
fn native_osnet_matches_the_onnx_reference_exports() {
    let all = crops();
    let batch: Vec<&[u8]> = all.iter().step_by(all.len() / 12).take(12).map(|(_, p)| p.as_slice()).collect();
    let n = batch.len();
    let x = preprocess::batch(&batch, 128, 256, Device::Cpu);
    let input: Vec<f32> = Vec::<f32>::try_from(x.flatten(0, -1)).unwrap();
    let e = extractor();
    let (fmap, global) = tch::no_grad(|| {
        let f = e.featuremap(&x, false);
        let g = e.global(&f, false);
        (f, g)
    });
    assert_eq!(fmap.size(), [n as i64, 128, 16, 8]);
    let max_diff = |ours: &Tensor, theirs: Vec<f32>| -> f64 {
        let t = Tensor::from_slice(&theirs).view(ours.size().as_slice());
        (ours - t).abs().max().double_value(&[])
    };
    let d_fmap = max_diff(&fmap, ort_run("osnet_x0_25_market1501_featuremap.onnx", &input, n));
    let d_global = max_diff(&global, ort_run("osnet_x0_25_market1501.onnx", &input, n));
    println!("batch {n}: max |Δ| feature map {d_fmap:.2e}, 512-d feature {d_global:.2e}");
    assert!(d_fmap <= 1e-4 && d_global <= 1e-4, "feature map {d_fmap:e}, global {d_global:e}");
}

/// Rank-1 and mAP of cosine retrieval: each crop queries all others, crops of
/// the same identity within 10 frames excluded (near-duplicates).
fn retrieval(ids: &[u32], frames: &[u32], feats: &Tensor) -> (f64, f64, f64, f64) {
    let f = feats / feats.norm_scalaropt_dim(2, [1i64].as_slice(), true).clamp_min(1e-12);
    let sim = f.matmul(&f.transpose(0, 1));
    let sim: Vec<Vec<f32>> = Vec::<Vec<f32>>::try_from(sim).unwrap();
    let (mut r1, mut ap_sum, mut nq) = (0.0, 0.0, 0.0);
    let (mut same, mut ns, mut diff, mut nd) = (0.0, 0.0, 0.0, 0.0);
    for q in 0..ids.len() {
        let mut cand: Vec<(f32, bool)> =
            (0..ids.len()).filter(|&g| g != q && !(ids[g] == ids[q] && frames[g].abs_diff(frames[q]) <= 10)).map(|g| (sim[q][g], ids[g] == ids[q])).collect();
        for (s, m) in &cand {
            if *m {
                same += *s as f64;
                ns += 1.0
            } else {
                diff += *s as f64;
                nd += 1.0
            }
        }
        if !cand.iter().any(|c| c.1) {
            continue;
        }
        cand.sort_by(|a, b| b.0.total_cmp(&a.0));
        nq += 1.0;
        r1 += f64::from(u8::from(cand[0].1));
        let (mut hits, mut ap) = (0.0, 0.0);
        for (rank, c) in cand.iter().enumerate() {
            if c.1 {
                hits += 1.0;
                ap += hits / (rank + 1) as f64;
            }
        }
        ap_sum += ap / hits;
    }
    (r1 / nq, ap_sum / nq, same / ns, diff / nd)
}

#[test]
fn retrieval_on_pets09_crops_beats_its_floors() {
    let dir = shared().join("data/pets09_s2l1/reid_crops");
    let all = crops();
    let mut frames = Vec::new();
    let mut ids_dir: Vec<_> = std::fs::read_dir(&dir).unwrap().flatten().map(|e| e.path()).collect();
    ids_dir.sort();
    for d in ids_dir {
        let mut fs: Vec<_> = std::fs::read_dir(&d).unwrap().flatten().map(|e| e.path()).collect();
        fs.sort();
        frames.extend(fs.iter().map(|f| f.file_stem().unwrap().to_str().unwrap().parse::<u32>().unwrap()));
    }
    let ids: Vec<u32> = all.iter().map(|(i, _)| *i).collect();
    assert_eq!(ids.len(), 821);
    let e = extractor();
    let mut fmaps = Vec::new();
    for chunk in all.chunks(64) {
        let patches: Vec<&[u8]> = chunk.iter().map(|(_, p)| p.as_slice()).collect();
        let x = preprocess::batch(&patches, 128, 256, Device::Cpu);
        fmaps.push(tch::no_grad(|| e.featuremap(&x, false)));
    }
    let fmap = Tensor::cat(&fmaps, 0);
    let global = tch::no_grad(|| e.global(&fmap, false));
    let pooled = fmap.mean_dim([2i64, 3].as_slice(), false, Kind::Float);
    // Fixed thirds of the map as head-torso / legs / feet parts, concatenated.
    let h = fmap.size()[2];
    let parts: Vec<Tensor> = [(0, h / 3), (h / 3, 2 * h / 3), (2 * h / 3, h)]
        .iter()
        .map(|(a, b)| {
            let p = fmap.narrow(2, *a, b - a).mean_dim([2i64, 3].as_slice(), false, Kind::Float);
            &p / p.norm_scalaropt_dim(2, [1i64].as_slice(), true).clamp_min(1e-12)
        })
        .collect();
    let parts = Tensor::cat(&parts, 1);
    for (name, feats, floor_r1, floor_map) in [
        ("512-d embedding", &global, FLOOR_GLOBAL.0, FLOOR_GLOBAL.1),
        ("pooled feature map", &pooled, FLOOR_POOLED.0, FLOOR_POOLED.1),
        ("3 parts concatenated", &parts, FLOOR_PARTS.0, FLOOR_PARTS.1),
    ] {
        let (r1, map, same, diff) = retrieval(&ids, &frames, feats);
        println!("{name:<22} rank-1 {r1:.3} mAP {map:.3}  mean cosine same-id {same:.3} other-id {diff:.3}");
        assert!(r1 >= floor_r1 && map >= floor_map, "{name}: rank-1 {r1:.3} (floor {floor_r1}), mAP {map:.3} (floor {floor_map})");
        assert!(same > diff);
    }
}

/// The frame path cut before conv3 (the trainer's first trainable stage): the
/// head's output of a crop, run through the tail, is the whole graph's feature
/// map to the bit, with the pretrained weights and with changed conv3+ weights,
/// and whatever batch the heads were computed in.
#[test]
fn the_frame_path_cut_before_the_trainable_stages_computes_the_whole_graph() {
    use rpf_reid::model::onnx_frame_path::{patched_model, read_graph, split_model, OnnxFramePath};
    let all = crops();
    let batch: Vec<&[u8]> = all.iter().step_by(all.len() / 8).take(8).map(|(_, p)| p.as_slice()).collect();
    let x = preprocess::batch(&batch, 128, 256, Device::Cpu);
    let model = shared().join("models/osnet_x0_25_market1501_featuremap.onnx");
    let graph = read_graph(&model).unwrap();
    let e = extractor();
    let check = |e: &Extractor, what: &str| {
        let bytes = patched_model(&model, &graph, e).unwrap();
        let split = split_model(&model, &bytes, "conv3", Some(&[64, 32, 16])).unwrap();
        let mut whole = OnnxFramePath::from_bytes(&model, &bytes, 2).unwrap();
        let mut head = OnnxFramePath::part_from_bytes(&model, &split.head, 2, "images").unwrap();
        let mut tail = OnnxFramePath::part_from_bytes(&model, &split.tail, 2, &split.boundary).unwrap();
        let expected = whole.featuremap(&x).unwrap();
        let heads = head.featuremap(&x).unwrap();
        assert_eq!(heads.size(), [8, 64, 32, 16]);
        // Heads one at a time, as samples enter the memory.
        let one_by_one = Tensor::cat(&(0..8).map(|i| head.featuremap(&x.narrow(0, i, 1)).unwrap()).collect::<Vec<_>>(), 0);
        for (h, how) in [(&heads, "heads in one batch"), (&one_by_one, "heads one by one")] {
            let got = tail.featuremap(h).unwrap();
            let d = (&got - &expected).abs().max().double_value(&[]);
            println!("{what}, {how}: max |Δ| against the whole graph {d:.2e}");
            assert_eq!(d, 0.0, "{what}, {how}");
        }
    };
    check(&e, "pretrained weights");
    perturb_from_conv3(&e, 11);
    check(&e, "perturbed conv3+ weights");
    // A stage the graph does not have, and a cut where the graph is not a chain, are errors naming the file.
    let bytes = patched_model(&model, &graph, &e).unwrap();
    let e1 = split_model(&model, &bytes, "conv9", None).err().unwrap().to_string();
    assert!(e1.contains("conv9") && e1.contains("featuremap.onnx"), "{e1}");
}

// First honest measurement less 0.03, as (rank-1, mAP): measured 0.648/0.543,
// 0.630/0.537 and 0.658/0.543 (pretrained Market-1501 OSNet x0_25).
const FLOOR_GLOBAL: (f64, f64) = (0.618, 0.513);
const FLOOR_POOLED: (f64, f64) = (0.600, 0.507);
const FLOOR_PARTS: (f64, f64) = (0.628, 0.513);

#[test]
fn onnx_frame_path_computes_the_libtorch_network_also_with_changed_weights() {
    use rpf_reid::model::onnx_frame_path::OnnxFramePath;
    let all = crops();
    let batch: Vec<&[u8]> = all.iter().step_by(all.len() / 8).take(8).map(|(_, p)| p.as_slice()).collect();
    let x = preprocess::batch(&batch, 128, 256, Device::Cpu);
    let model = shared().join("models/osnet_x0_25_market1501_featuremap.onnx");
    let e = extractor();
    let check = |e: &Extractor, what: &str| {
        let mut ort = OnnxFramePath::build(&model, e, 2).unwrap();
        let theirs = ort.featuremap(&x).unwrap();
        let ours = tch::no_grad(|| e.featuremap(&x, false));
        let d = (ours - theirs).abs().max().double_value(&[]);
        println!("{what}: max |Δ| feature map {d:.2e}");
        assert!(d <= 1e-4, "{what}: {d}");
    };
    check(&e, "pretrained weights");
    // As the trainer would change them: every tensor from conv3 on, BN statistics included.
    perturb_from_conv3(&e, 7);
    check(&e, "perturbed conv3+ weights");
}

#[test]
fn the_pretrained_anchor_keeps_its_features_when_the_trainer_changes_the_weights() {
    use rpf_proto::{BodyParts, Orientation, TensorDtype};
    use rpf_reid::target_reid::TargetReid;
    use rpf_reid::target_selection::InitialTarget;
    let all = crops();
    let patches: Vec<&[u8]> = all.iter().step_by(all.len() / 8).take(8).map(|(_, p)| p.as_slice()).collect();
    let meta = vec![(BodyParts::default(), Orientation::Unknown); patches.len()];
    let config = rpf_reid::ReidConfig {
        weights: shared().join("models/osnet_x0_25_market1501.safetensors").display().to_string(),
        onnx_featuremap: shared().join("models/osnet_x0_25_market1501_featuremap.onnx").display().to_string(),
        pretrained_anchor: true,
        ..Default::default()
    };
    let mut reid = TargetReid::new(&config, InitialTarget::TrackId(1), Device::Cpu).unwrap();
    let before = reid.anchor_features(&patches, &meta);
    // Trainer weights as an update would bring them: every conv3+ weight changed.
    let mut w = reid.export_weights("conv3", 1);
    for (i, t) in w.tensors.iter_mut().enumerate().filter(|(_, t)| t.name.ends_with(".weight") && t.dtype == TensorDtype::F32) {
        for (k, c) in t.data.chunks_exact_mut(4).enumerate() {
            let x = f32::from_le_bytes([c[0], c[1], c[2], c[3]]) * (1.0 + 0.2 * ((i * 31 + k) as f32).sin());
            c.copy_from_slice(&x.to_le_bytes());
        }
    }
    w.checksum = w.compute_checksum();
    reid.apply_weights(&w).unwrap();
    reid.wait_for_weights();
    assert_eq!(reid.weights_version(), 1);
    let after = reid.anchor_features(&patches, &meta);
    // The learned frame path now computes other features; the anchor's are the pretrained ones still.
    let learned = {
        let mut fresh = TargetReid::new(&config, InitialTarget::TrackId(1), Device::Cpu).unwrap();
        fresh.apply_weights(&w).unwrap();
        fresh.wait_for_weights();
        fresh.frame_path_features(&patches, &meta)
    };
    let max_diff = |a: &[rpf_reid::part_features::PartFeatures], b: &[rpf_reid::part_features::PartFeatures]| {
        a.iter().zip(b).flat_map(|(x, y)| x.features.iter().flatten().zip(y.features.iter().flatten()).map(|(p, q)| (p - q).abs())).fold(0f32, f32::max)
    };
    let (kept, moved) = (max_diff(&before, &after), max_diff(&before, &learned));
    println!("anchor features before/after the update: max |Δ| {kept:.2e}; learned frame path against pretrained: {moved:.2e}");
    assert!(kept <= 1e-5, "the anchor moved with the trainer's weights: {kept}");
    assert!(moved > 1e-2, "the update did not change the learned features ({moved}), so this test shows nothing");
    // What the anchor holds against track ids survives a restart with the rest of the snapshot.
    let mut snap = reid.snapshot("test", 0);
    snap.anchor_contradicted = vec![4, 9];
    let mut restarted = TargetReid::new(&config, InitialTarget::TrackId(1), Device::Cpu).unwrap();
    restarted.restore(&snap).unwrap();
    assert_eq!(restarted.snapshot("test", 0).anchor_contradicted, vec![4, 9]);
}

/// A weight version adopted where the frame path is cut: the memory's features
/// come from the tails of its cached heads (computed once per sample, by the
/// first build that finds none) and are what the libtorch network computes from
/// the patches with the same weights.
#[test]
fn a_weight_version_recomputes_the_memory_from_its_cached_heads_like_from_its_patches() {
    use rpf_proto::{BodyParts, Orientation, SampleLabel, TensorDtype};
    use rpf_reid::part_features::PartFeatures;
    use rpf_reid::short_term_memory::MemorySample;
    use rpf_reid::target_reid::TargetReid;
    use rpf_reid::target_selection::InitialTarget;
    let all = crops();
    let picked: Vec<&(u32, Vec<u8>)> = all.iter().step_by(all.len() / 20).take(20).collect();
    let config = rpf_reid::ReidConfig {
        weights: shared().join("models/osnet_x0_25_market1501.safetensors").display().to_string(),
        onnx_featuremap: shared().join("models/osnet_x0_25_market1501_featuremap.onnx").display().to_string(),
        ..Default::default()
    };
    let versions: Vec<_> = (1..=2u64)
        .map(|v| {
            let mut w = TargetReid::new(&config, InitialTarget::TrackId(1), Device::Cpu).unwrap().export_weights("conv3", v);
            for (i, t) in w.tensors.iter_mut().enumerate().filter(|(_, t)| t.name.ends_with(".weight") && t.dtype == TensorDtype::F32) {
                for (k, c) in t.data.chunks_exact_mut(4).enumerate() {
                    let x = f32::from_le_bytes([c[0], c[1], c[2], c[3]]) * (1.0 + 0.2 * ((v as usize * 7 + i * 31 + k) as f32).sin());
                    c.copy_from_slice(&x.to_le_bytes());
                }
            }
            w.checksum = w.compute_checksum();
            w
        })
        .collect();
    // The same memory in both engines, restored (no heads cached), then both versions applied.
    let run = |engine: rpf_reid::Engine| {
        let mut reid = TargetReid::new(&rpf_reid::ReidConfig { engine, ..config.clone() }, InitialTarget::TrackId(1), Device::Cpu).unwrap();
        let mut snap = reid.snapshot("test", 0);
        snap.memory = picked
            .iter()
            .enumerate()
            .map(|(i, (id, patch))| MemorySample {
                id: i as u64,
                patch: patch.clone(),
                parts: BodyParts::default(),
                orientation: Orientation::Unknown,
                label: if *id == picked[0].0 { SampleLabel::Target } else { SampleLabel::Other },
                features: PartFeatures { features: vec![], visible: Default::default() },
                anchor: None,
                version: u64::MAX,
            })
            .collect();
        reid.restore(&snap).unwrap();
        let mut heads = vec![reid.cached_heads()];
        let pretrained = reid.snapshot("test", 0).memory;
        for w in &versions {
            reid.apply_weights(w).unwrap();
            reid.wait_for_weights();
            heads.push(reid.cached_heads());
        }
        assert_eq!(reid.weights_version(), 2);
        (pretrained, reid.snapshot("test", 0).memory, heads)
    };
    let (pretrained, cut, heads) = run(rpf_reid::Engine::OnnxRuntime);
    let n = cut.len();
    assert!(n >= 10, "the memory holds {n} samples");
    assert_eq!(heads, vec![Some(0), Some(n), Some(n)], "heads are computed by the first build and kept");
    let (_, reference, libtorch_heads) = run(rpf_reid::Engine::Libtorch);
    assert_eq!(libtorch_heads[0], None, "libtorch is not cut");
    let max_diff = |a: &[MemorySample], b: &[MemorySample]| {
        a.iter()
            .zip(b)
            .flat_map(|(x, y)| x.features.features.iter().flatten().zip(y.features.features.iter().flatten()).map(|(p, q)| (p - q).abs()))
            .fold(0f32, f32::max)
    };
    assert!(cut.iter().zip(&reference).all(|(a, b)| a.id == b.id && a.version == 2 && b.version == 2));
    let (same, moved) = (max_diff(&cut, &reference), max_diff(&cut, &pretrained));
    println!("memory after two versions, cut ONNX Runtime against libtorch from the patches: max |Δ| {same:.2e}; against the pretrained features {moved:.2e}");
    assert!(same <= 1e-4, "{same}");
    assert!(moved > 1e-2, "the versions did not change the memory's features ({moved}), so this test shows nothing");
}

/// Every crop of `id` under `reid_crops`, as (frame, 128×256 RGB), in frame order.
fn crops_of(id: u32) -> Vec<(u32, Vec<u8>)> {
    let dir = shared().join(format!("data/pets09_s2l1/reid_crops/{id:03}"));
    let mut files: Vec<_> = std::fs::read_dir(&dir).unwrap().flatten().map(|e| e.path()).collect();
    files.sort();
    files
        .into_iter()
        .map(|f| {
            let frame: u32 = f.file_stem().unwrap().to_str().unwrap().parse().unwrap();
            (frame, image::open(&f).unwrap().resize_exact(128, 256, image::imageops::FilterType::Triangle).into_rgb8().into_raw())
        })
        .collect()
}

/// PETS09 task 11's open-set failure, on the ground-truth crops: the target
/// (id 11, a dark jacket with red shoulders) leaves, and a woman in a red
/// jacket (id 10) enters where it left; the online learning scores her 0.92.
/// The witness, with the target's first crops and other people's as memory,
/// vouches for the target's later crops and not for her.
#[test]
fn the_witness_vouches_for_the_returning_target_and_not_for_the_woman_in_red() {
    use rpf_proto::{BodyParts, Orientation, SampleLabel};
    use rpf_reid::part_features::PartFeatures;
    use rpf_reid::short_term_memory::{MemorySample, ShortTermMemory};
    use rpf_reid::witness::Witness;

    let sample = |id: u64, patch: Vec<u8>, label| MemorySample {
        id,
        patch,
        parts: BodyParts::default(),
        orientation: Orientation::Front,
        label,
        features: PartFeatures { features: vec![vec![0.0]; rpf_reid::part_features::PARTS], visible: [false; rpf_reid::part_features::PARTS] },
        anchor: None,
        version: 0,
    };
    let target = crops_of(11);
    let cut = target[target.len() / 2].0;
    let mut memory = ShortTermMemory::keeping_views(64);
    let mut next = 0u64;
    for (_, p) in target.iter().filter(|(f, _)| *f < cut) {
        memory.push(sample(next, p.clone(), SampleLabel::Target));
        next += 1;
    }
    // The people seen beside the target before it left (not id 10, who enters after).
    for other in [1u32, 3, 4, 5, 6, 7, 8, 9] {
        for (_, p) in crops_of(other).into_iter().filter(|(f, _)| *f < cut).take(4) {
            memory.push(sample(next, p, SampleLabel::Other));
            next += 1;
        }
    }
    let mut witness = Witness::open(&shared().join("models/person-reidentification-retail-0248.onnx"), 2, (128, 256)).unwrap();
    let share_vouched = |witness: &mut Witness, crops: &[(u32, Vec<u8>)]| {
        let patches: Vec<&[u8]> = crops.iter().map(|(_, p)| p.as_slice()).collect();
        let said = witness.testify(&patches, &memory).unwrap();
        said.iter().filter(|t| t.expect("memory has both labels").vouches()).count() as f64 / said.len() as f64
    };
    let later: Vec<(u32, Vec<u8>)> = target.into_iter().filter(|(f, _)| *f >= cut).collect();
    let target_share = share_vouched(&mut witness, &later);
    let woman_share = share_vouched(&mut witness, &crops_of(10));
    eprintln!("vouched: target's later crops {target_share:.2}, id 10 {woman_share:.2}");
    assert!(target_share >= 0.9, "the witness vouched for only {target_share:.2} of the target's later crops");
    assert!(woman_share <= 0.1, "the witness vouched for {woman_share:.2} of the woman's crops");
}

/// A person the ground truth gives a new id when they come back (the people
/// file): their later crops against the earlier ids' crops, for each return.
/// The AUC is the share of (own later crop, other person's crop) pairs in which
/// the own crop is nearer (highest cosine) to the earlier crops.
fn return_aucs(ids: &[u32], feats: &[Vec<f32>]) -> Vec<(u32, f64)> {
    let people_file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/pets09_s2l1_people.txt");
    let people = rpf_evaluation::same_person::People::load(&people_file).unwrap();
    let people: Vec<Vec<u32>> = people.groups().iter().map(|g| g.iter().map(|&id| id as u32).collect()).collect();
    let best = |q: &[f32], gallery: &[usize]| gallery.iter().map(|&g| rpf_reid::part_features::similarity(q, &feats[g])).fold(f32::MIN, f32::max);
    let mut out = Vec::new();
    for person in &people {
        for k in 1..person.len() {
            let gallery: Vec<usize> = (0..ids.len()).filter(|&i| person[..k].contains(&ids[i])).collect();
            let own: Vec<f32> = (0..ids.len()).filter(|&i| ids[i] == person[k]).map(|i| best(&feats[i], &gallery)).collect();
            let others: Vec<f32> = (0..ids.len()).filter(|&i| !person.contains(&ids[i])).map(|i| best(&feats[i], &gallery)).collect();
            let above = own.iter().map(|o| others.iter().filter(|x| o > x).count()).sum::<usize>();
            out.push((person[k], above as f64 / (own.len() * others.len()) as f64));
        }
    }
    out
}

/// `[reid] part_pooling = "centred"` (README "Part pooling"): a person who comes
/// back in another part of the scene is framed by other background, which a
/// box's side columns hold most of. Weighing the columns towards the box's
/// centre must tell the returning person from everyone else better than the
/// paper's uniform average does, on the whole-body part feature.
#[test]
fn centred_pooling_tells_a_returning_person_from_the_others_better_than_uniform() {
    use rpf_proto::{BodyParts, Orientation};
    use rpf_reid::part_features::{part_features, PartPooling, WHOLE};
    let all = crops();
    let ids: Vec<u32> = all.iter().map(|(i, _)| *i).collect();
    let e = extractor();
    let mut fmaps = Vec::new();
    for chunk in all.chunks(64) {
        let patches: Vec<&[u8]> = chunk.iter().map(|(_, p)| p.as_slice()).collect();
        fmaps.push(tch::no_grad(|| e.featuremap(&preprocess::batch(&patches, 128, 256, Device::Cpu), false)));
    }
    let fmap = Tensor::cat(&fmaps, 0);
    let n = ids.len();
    let mean_auc = |pooling: PartPooling| {
        let pf = part_features(&fmap, &vec![BodyParts::default(); n], &vec![Orientation::Front; n], pooling);
        let whole: Vec<Vec<f32>> = pf.into_iter().map(|p| p.features[WHOLE].clone()).collect();
        let aucs = return_aucs(&ids, &whole);
        let text: Vec<String> = aucs.iter().map(|(id, a)| format!("{id}: {a:.3}")).collect();
        let mean = aucs.iter().map(|(_, a)| a).sum::<f64>() / aucs.len() as f64;
        println!("{pooling}: returns {} (mean {mean:.3})", text.join(", "));
        assert_eq!(aucs.len(), 9, "the people file's returns");
        mean
    };
    let (uniform, centred) = (mean_auc(PartPooling::Uniform), mean_auc(PartPooling::Centred));
    assert!(uniform > 0.85, "uniform pooling's returns: mean AUC {uniform:.3}");
    assert!(centred > uniform + 0.005, "centred {centred:.3} against uniform {uniform:.3}");
}
