//! Resume after a crash, on disk: the newest valid checkpoint plus the journal
//! rebuild the long-term memory; a truncated newest checkpoint falls back to
//! the one before it, a torn journal tail is ignored, and both are reported.

mod common;

use std::path::PathBuf;

use common::*;
use rpf_proto::SampleLabel;
use rpf_trainer::checkpoint::StateStore;
use rpf_trainer::online_trainer::OnlineTrainer;
use rpf_trainer::TrainerConfig;
use tch::Device;

fn config() -> TrainerConfig {
    TrainerConfig { batch_size: 16, long_term_size: 32, memory: rpf_trainer::consolidation::Strategy::Reservoir, ..Default::default() }
}

fn trainer() -> OnlineTrainer {
    OnlineTrainer::new(&config(), &model_config(), Device::Cpu).unwrap()
}

fn state_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rpf-ckpt-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Feeds `n` crops of identity 1 (targets) and of 2–5 (others), stepping after each four.
fn feed(t: &mut OnlineTrainer, store: &mut StateStore, pool: &[(Vec<u8>, SampleLabel)], range: std::ops::Range<usize>) {
    for i in range {
        let (p, l) = &pool[i % pool.len()];
        t.add_sample(sample(p.clone(), *l));
        if i % 4 == 3 {
            t.step();
            let published = (i % 8 == 7).then(|| t.export_weights().version);
            store.journal(t, published).unwrap();
        }
    }
    store.flush().unwrap();
}

fn pool() -> Vec<(Vec<u8>, SampleLabel)> {
    let mut v: Vec<_> = crops(1).into_iter().take(30).map(|p| (p, SampleLabel::Target)).collect();
    for id in [2, 3, 4, 5] {
        v.extend(crops(id).into_iter().take(10).map(|p| (p, SampleLabel::Other)));
    }
    // Interleave targets and others as frames would.
    let (t, o): (Vec<_>, Vec<_>) = v.into_iter().partition(|(_, l)| *l == SampleLabel::Target);
    t.into_iter().zip(o).flat_map(|(a, b)| [a, b]).collect()
}

/// Reid's samples message `seq` (chained to `seq - 1`), of the pool's crops `range`.
fn message(pool: &[(Vec<u8>, SampleLabel)], seq: u64, range: std::ops::Range<usize>) -> rpf_proto::TrainingSamples {
    rpf_proto::TrainingSamples {
        frame_seq: seq * 10,
        seq,
        samples: range
            .map(|i| {
                let (p, l) = &pool[i % pool.len()];
                rpf_proto::TrainingSample {
                    sample_id: i as u64,
                    frame_seq: seq * 10,
                    track_id: 1,
                    label: *l,
                    orientation: rpf_proto::Orientation::Unknown,
                    parts: full_body(),
                    patch: rpf_proto::Patch { width: 128, height: 256, rgb: p.clone() },
                }
            })
            .collect(),
        previous_seq: seq.checked_sub(1),
    }
}

#[test]
fn resume_rebuilds_memory_and_falls_back_past_a_truncated_checkpoint() {
    tch::set_num_threads(2);
    let dir = state_dir("fallback");
    let pool = pool();
    let mut t = trainer();
    let mut store = StateStore::open(&dir).unwrap();
    store.resume(&mut t).unwrap(); // fresh: writes checkpoint 1
    feed(&mut t, &mut store, &pool, 0..24);
    store.checkpoint(&mut t).unwrap(); // checkpoint 2, journal 2
    feed(&mut t, &mut store, &pool, 24..48);
    let (ids, version) = (t.memory.long.ids(), t.version());
    assert!(ids.len() > 8, "memory filled: {ids:?}");
    drop(store);

    // Clean resume: checkpoint 2 + journal 2.
    let mut r = trainer();
    let resume = StateStore::open(&dir).unwrap().resume(&mut r).unwrap();
    println!("clean: {}", resume.describe());
    assert_eq!(resume.checkpoint, Some(2));
    assert!(resume.warnings.is_empty(), "{:?}", resume.warnings);
    assert_eq!(r.memory.long.ids(), ids);
    assert!(r.version() >= version, "version continues: {} vs {version}", r.version());

    // That resume wrote checkpoint 3 (a copy of the same state); truncate it.
    let newest = dir.join("checkpoint-3.bin");
    let len = std::fs::metadata(&newest).unwrap().len();
    std::fs::OpenOptions::new().write(true).open(&newest).unwrap().set_len(len / 2).unwrap();
    let mut f = trainer();
    let resume = StateStore::open(&dir).unwrap().resume(&mut f).unwrap();
    println!("after truncation: {}", resume.describe());
    assert_eq!(resume.checkpoint, Some(2), "fell back to the previous checkpoint");
    assert!(resume.warnings.iter().any(|w| w.contains("checkpoint-3.bin") && w.contains("truncated")), "{:?}", resume.warnings);
    assert_eq!(f.memory.long.ids(), ids, "checkpoint 2 + journals 2 and 3 rebuild the same memory");
    assert!(f.version() >= version);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_torn_journal_tail_loses_only_the_torn_record() {
    tch::set_num_threads(2);
    let dir = state_dir("torn");
    let pool = pool();
    let mut t = trainer();
    let mut store = StateStore::open(&dir).unwrap();
    store.resume(&mut t).unwrap();
    feed(&mut t, &mut store, &pool, 0..20);
    let before_last = t.memory.long.ids();
    // One more negative, journaled alone, then torn in half.
    let extra = t.add_sample(sample(crops(6)[0].clone(), SampleLabel::Other));
    store.journal(&mut t, None).unwrap();
    store.flush().unwrap();
    assert!(t.memory.long.contains(extra));
    drop(store);
    let journal = dir.join("journal-1.log");
    let len = std::fs::metadata(&journal).unwrap().len();
    std::fs::OpenOptions::new().write(true).open(&journal).unwrap().set_len(len - 100).unwrap();

    let mut r = trainer();
    let resume = StateStore::open(&dir).unwrap().resume(&mut r).unwrap();
    println!("{}", resume.describe());
    assert!(resume.warnings.iter().any(|w| w.contains("journal-1.log") && w.contains("torn tail")), "{:?}", resume.warnings);
    assert!(!r.memory.long.contains(extra), "the torn record is not replayed");
    assert_eq!(r.memory.long.ids(), before_last, "every record before it is");
    std::fs::remove_dir_all(&dir).ok();
}

/// issue #17: what the trainer took from reid (S and where each reid's chain
/// stands) is rebuilt by a resume, from the checkpoint and the journal after
/// it, so what it acknowledged survives a crash.
#[test]
fn resume_rebuilds_the_short_term_memory_and_the_samples_chains() {
    tch::set_num_threads(2);
    let dir = state_dir("short");
    let pool = pool();
    let message = |seq: u64, range: std::ops::Range<usize>| message(&pool, seq, range);
    let mut t = trainer();
    let mut store = StateStore::open(&dir).unwrap();
    store.resume(&mut t).unwrap();
    for seq in 1..=6u64 {
        let start = (seq as usize - 1) * 4;
        let kept = t.take_samples(77, &message(seq, start..start + 4));
        store.journal_samples(77, seq, &kept).unwrap();
        if seq == 3 {
            store.checkpoint(&mut t).unwrap(); // messages 1–3 in the checkpoint, 4–6 in the journal after it
        }
    }
    store.flush().unwrap();
    let short: Vec<u64> = t.memory.short_iter().map(|s| s.id).collect();
    assert_eq!(short.len(), 24, "every sample is in S");
    drop(store);

    let mut r = trainer();
    let resume = StateStore::open(&dir).unwrap().recover(&mut r).unwrap();
    assert!(resume.warnings.is_empty(), "{:?}", resume.warnings);
    assert_eq!(r.memory.short_iter().map(|s| s.id).collect::<Vec<_>>(), short, "S as it was, in order");
    assert_eq!(r.sample_chains().get(&77), Some(&6), "reid 77's chain at its last message");
    assert_eq!(r.memory.short_iter().map(|s| s.rgb.clone()).collect::<Vec<_>>(), t.memory.short_iter().map(|s| s.rgb.clone()).collect::<Vec<_>>());
    // New samples get ids after the recovered ones.
    let next = r.take_samples(77, &message(7, 0..1));
    assert!(next[0].id > *short.iter().max().unwrap());
}

/// A weights version is on disk before it goes out: a trainer killed right
/// after publishing resumes above it, so reid never gets two different sets of
/// weights under one number. The journal's own flush timer is an hour here, so
/// only the flush that publishing does can put the version on disk.
#[test]
fn every_published_version_is_on_disk_before_it_goes_out() {
    use rpf_trainer::worker::{Worker, WorkerConfig};
    use std::time::{Duration, Instant};
    tch::set_num_threads(2);
    let dir = state_dir("publish");
    let pool = pool();
    let mut t = trainer();
    let mut store = StateStore::open(&dir).unwrap();
    let resume = store.resume(&mut t).unwrap();
    let config = WorkerConfig {
        publish_interval: Duration::ZERO,
        checkpoint_interval: Duration::from_secs(3600),
        journal_flush: Duration::from_secs(3600),
        status_interval: Duration::from_secs(3600),
        queue: 8,
        signer: None,
    };
    let worker = Worker::spawn(t, store, resume, config);
    for seq in 1..=4u64 {
        let start = (seq as usize - 1) * 8;
        assert!(worker.offer(77, message(&pool, seq, start..start + 8)));
    }
    // Versions published after the last samples arrived: no samples flush covers them.
    let mut weights = worker.weights.clone();
    let (mut checked, mut last_checked) = (0, None);
    let deadline = Instant::now() + Duration::from_secs(120);
    while checked < 3 {
        assert!(Instant::now() < deadline, "the worker published {checked} versions in 120 s");
        let published = weights.borrow_and_update().as_ref().map(|w| w.version);
        let Some(published) = published.filter(|v| Some(*v) != last_checked) else {
            std::thread::sleep(Duration::from_millis(50));
            continue;
        };
        last_checked = Some(published);
        let mut r = trainer();
        let resume = StateStore::open(&dir).unwrap().recover(&mut r).unwrap();
        println!("version {published} out; on disk: {} → version {}", resume.describe(), r.version());
        assert!(r.version() >= published, "version {published} went out but a restart would resume at {}", r.version());
        checked += 1;
    }
    worker.stop().unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}
