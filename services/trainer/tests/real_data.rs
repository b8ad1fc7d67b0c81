//! Training on real PETS09 crops: the loss falls, the ridge classifier gets
//! better on held-out crops, the frozen stages do not move, and keyframe
//! selection tells a repeat from a new appearance.

mod common;

use common::*;
use rpf_model::mixed_precision::Precision;
use rpf_proto::SampleLabel;
use rpf_reid::ridge::Ridge;
use rpf_trainer::online_trainer::OnlineTrainer;
use rpf_trainer::TrainerConfig;
use tch::{Device, Kind, Tensor};

/// Identity 9 is one the pretrained features separate least well from the rest
/// (held-out balanced accuracy 0.89 with a ridge on whole-body features, 0.97 for identity 1).
const TARGET: u32 = 9;
const OTHERS: [u32; 16] = [1, 2, 3, 4, 5, 6, 7, 10, 11, 12, 13, 14, 15, 16, 17, 19];

/// Training and held-out crops: alternate crops of each identity.
fn split(id: u32) -> (Vec<Vec<u8>>, Vec<Vec<u8>>) {
    let all = crops(id);
    let (mut train, mut held) = (Vec::new(), Vec::new());
    for (i, c) in all.into_iter().enumerate() {
        if i % 2 == 0 {
            train.push(c)
        } else {
            held.push(c)
        }
    }
    (train, held)
}

/// Whole-body features (pooled feature map, L2-normalised) of patches under the trainer's current weights.
fn features(t: &OnlineTrainer, patches: &[Vec<u8>]) -> Vec<Vec<f32>> {
    let refs: Vec<&[u8]> = patches.iter().map(|p| p.as_slice()).collect();
    let x = rpf_model::preprocess::batch(&refs, 128, 256, Device::Cpu);
    let f = tch::no_grad(|| t.extractor().featuremap(&x, false)).mean_dim([2i64, 3].as_slice(), false, Kind::Float);
    let f = &f / f.norm_scalaropt_dim(2, [1i64].as_slice(), true);
    Vec::<Vec<f32>>::try_from(f).unwrap()
}

/// Balanced accuracy of a ridge classifier fit on the training crops, on the held-out ones.
fn ridge_accuracy(t: &OnlineTrainer, train: &[(Vec<u8>, bool)], held: &[(Vec<u8>, bool)]) -> f64 {
    let ftrain = features(t, &train.iter().map(|(p, _)| p.clone()).collect::<Vec<_>>());
    let y: Vec<f64> = train.iter().map(|(_, l)| *l as u8 as f64).collect();
    let refs: Vec<&[f32]> = ftrain.iter().map(|f| f.as_slice()).collect();
    let r = Ridge::fit(&refs, &y, 1.0).unwrap();
    let fheld = features(t, &held.iter().map(|(p, _)| p.clone()).collect::<Vec<_>>());
    let (mut tp, mut pos, mut tn, mut neg) = (0.0, 0.0, 0.0, 0.0);
    for (f, (_, l)) in fheld.iter().zip(held) {
        let yes = r.predict(f) > 0.5;
        if *l {
            pos += 1.0;
            tp += yes as u8 as f64
        } else {
            neg += 1.0;
            tn += !yes as u8 as f64
        }
    }
    (tp / pos + tn / neg) / 2.0
}

fn frozen_snapshot(t: &OnlineTrainer) -> Vec<(String, Tensor)> {
    let mut v: Vec<(String, Tensor)> = t
        .extractor()
        .vs
        .variables()
        .into_iter()
        .filter(|(n, _)| n.starts_with("conv1.") || n.starts_with("conv2."))
        .map(|(n, t)| (n, t.detach().copy()))
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

/// One fixed batch at `precision`: S holds every sample given (all crops count as front views), L is off.
fn fixed_batch_config(precision: Precision) -> TrainerConfig {
    TrainerConfig { memory: rpf_trainer::consolidation::Strategy::None, short_term_size: 128, precision, ..Default::default() }
}

/// Fifty steps on one fixed batch of real crops at `precision`: the loss falls, the
/// held-out ridge accuracy rises, the frozen stages do not move. Returns the losses.
fn fifty_steps(precision: Precision) -> Vec<f32> {
    tch::set_num_threads(2);
    // 32 per class.
    let mut t = OnlineTrainer::new(&fixed_batch_config(precision), &model_config(), Device::Cpu).unwrap();
    let (target_train, target_held) = split(TARGET);
    let mut train: Vec<(Vec<u8>, bool)> = target_train.iter().take(32).map(|p| (p.clone(), true)).collect();
    let mut held: Vec<(Vec<u8>, bool)> = target_held.iter().map(|p| (p.clone(), true)).collect();
    for id in OTHERS {
        let (tr, he) = split(id);
        train.extend(tr.into_iter().take(2).map(|p| (p, false)));
        held.extend(he.into_iter().map(|p| (p, false)));
    }
    for (p, l) in &train {
        t.add_sample(sample(p.clone(), if *l { SampleLabel::Target } else { SampleLabel::Other }));
    }
    let frozen_before = frozen_snapshot(&t);
    let acc_before = ridge_accuracy(&t, &train, &held);
    let losses: Vec<f32> = (0..50).map(|_| t.step().expect("a batch").total).collect();
    let acc_after = ridge_accuracy(&t, &train, &held);
    let first = losses[..5].iter().sum::<f32>() / 5.0;
    let last = losses[45..].iter().sum::<f32>() / 5.0;
    println!(
        "{precision}: loss: first 5 steps {first:.4}, last 5 {last:.4}; held-out ridge balanced accuracy {acc_before:.4} → {acc_after:.4} ({} held-out crops)",
        held.len()
    );
    assert!(last < first * 0.7, "loss {first} → {last}");
    assert!(acc_after > acc_before, "held-out accuracy {acc_before} → {acc_after}");
    for ((name, before), (_, after)) in frozen_before.iter().zip(frozen_snapshot(&t)) {
        assert!(before.equal(&after), "frozen {name} changed");
    }
    assert_eq!(frozen_before.len(), frozen_snapshot(&t).len());
    assert!(frozen_before.iter().any(|(n, _)| n.ends_with("running_mean")), "BN statistics are among the checked tensors");
    // Whatever the products were computed in, the weights stay fp32 (what reid's frame path takes).
    for (name, v) in t.extractor().vs.variables() {
        assert_eq!(v.kind(), Kind::Float, "{name}");
    }
    losses
}

#[test]
fn fifty_steps_on_a_real_batch_lower_the_loss_and_help_the_classifier() {
    fifty_steps(Precision::Fp32);
}

/// bf16 products (`[trainer] precision = "bf16"`): from the same state, the
/// per-sample losses are those of fp32 within bf16's rounding, and fifty bf16
/// steps learn (the loss falls, the held-out ridge accuracy rises).
#[test]
fn bf16_steps_compute_what_fp32_does_and_learn() {
    tch::set_num_threads(2);
    let mut fp32 = OnlineTrainer::new(&fixed_batch_config(Precision::Fp32), &model_config(), Device::Cpu).unwrap();
    for id in [TARGET, 1, 4, 12] {
        for p in crops(id).into_iter().step_by(7).take(8) {
            fp32.add_sample(sample(p, if id == TARGET { SampleLabel::Target } else { SampleLabel::Other }));
        }
    }
    let mut bf16 = OnlineTrainer::new(&fixed_batch_config(Precision::Bf16), &model_config(), Device::Cpu).unwrap();
    bf16.restore(&fp32.state()).unwrap();
    assert_eq!(bf16.compute_kind(), Kind::BFloat16);
    let samples: Vec<_> = fp32.memory.short_iter().cloned().collect();
    let (a, b) = (fp32.sample_losses(&samples), bf16.sample_losses(&samples));
    let mean = a.iter().sum::<f32>() / a.len() as f32;
    let worst = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
    println!("{} samples: mean loss fp32 {mean:.4}, bf16 {:.4}; largest difference {worst:.4}", a.len(), b.iter().sum::<f32>() / b.len() as f32);
    assert!(worst < 0.05 * mean, "per-sample losses differ by up to {worst} (mean {mean})");
    fifty_steps(Precision::Bf16);
}

#[test]
fn keyframe_selection_rejects_a_repeat_and_accepts_a_new_appearance() {
    tch::set_num_threads(2);
    let config = TrainerConfig { memory: rpf_trainer::consolidation::Strategy::Reservoir, batch_size: 32, ..Default::default() };
    let mut t = OnlineTrainer::new(&config, &model_config(), Device::Cpu).unwrap();
    let (target, _) = split(1);
    for p in target.iter().take(16) {
        t.add_sample(sample(p.clone(), SampleLabel::Target));
    }
    for id in [2, 3, 4, 5, 11, 12, 13, 14] {
        for p in split(id).0.into_iter().take(2) {
            t.add_sample(sample(p, SampleLabel::Other));
        }
    }
    for _ in 0..20 {
        t.step().unwrap();
    }
    // The newest target crop again, then a crop of another person labelled as the target.
    let repeat = t.add_sample(sample(target[15].clone(), SampleLabel::Target));
    t.step().unwrap();
    let stranger = t.add_sample(sample(crops(9)[40].clone(), SampleLabel::Target));
    let report = t.step().unwrap();
    println!("last step loss {:.4}; acceptance so far {:.2}", report.total, t.keyframes.acceptance_rate());
    assert!(!t.memory.long.contains(repeat), "a repeated crop is not a keyframe");
    assert!(t.memory.long.contains(stranger), "a new appearance is a keyframe");
}

#[test]
fn every_memory_strategy_trains_on_real_crops_within_its_memory_bounds() {
    tch::set_num_threads(2);
    let target = crops(1);
    let others: Vec<Vec<u8>> = [2u32, 3, 4, 5, 11, 12].iter().flat_map(|id| crops(*id).into_iter().take(8)).collect();
    use rpf_trainer::consolidation::Strategy;
    for memory in [Strategy::Reservoir, Strategy::Mir, Strategy::BioSlam, Strategy::Latest, Strategy::None] {
        // |L| = 16: 4 per buffer, so every strategy has to consolidate.
        let config = TrainerConfig { memory, batch_size: 16, short_term_size: 16, long_term_size: 16, ..Default::default() };
        let mut t = OnlineTrainer::new(&config, &model_config(), Device::Cpu).unwrap();
        let mut steps = 0;
        for i in 0..24 {
            t.add_sample(sample(target[i * 3].clone(), SampleLabel::Target));
            t.add_sample(sample(others[i * 2].clone(), SampleLabel::Other));
            if i % 3 == 2 {
                let r = t.step().unwrap_or_else(|| panic!("{memory}: no batch"));
                assert!(r.total.is_finite() && r.batch <= 16, "{memory}: {r:?}");
                steps += 1;
            }
        }
        for b in t.memory.long.buffers() {
            assert!(b.len() <= b.capacity, "{memory}: {:?}", b.key);
        }
        let stored = t.memory.long.len();
        println!("{memory:<9} {steps} steps, L holds {stored}, keyframe acceptance {:.2}", t.keyframes.acceptance_rate());
        if memory == Strategy::None {
            assert_eq!(stored, 0);
        } else {
            assert!(t.memory.long.buffer(rpf_trainer::sample::BufferKey::OtherFront).is_full(), "{memory}: negatives fill L");
        }
    }
}
