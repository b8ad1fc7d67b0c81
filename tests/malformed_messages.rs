//! Malformed payloads on a real topic: the subscriber keeps running, delivers
//! only the valid messages, and counts every rejected one in its stats.

use std::time::Duration;

use crate::common::*;
use rpf_proto::pubsub::{Delivery, Publisher, Subscriber};
use rpf_proto::stats::StatsRegistry;
use rpf_proto::topics::FRAMES;
use rpf_proto::{Frame, Keys, PixelEncoding};

fn frame(seq: u64) -> Frame {
    Frame { seq, source_index: seq, source: "test".into(), width: 2, height: 1, encoding: PixelEncoding::Rgb8, data: vec![1, 2, 3, 4, 5, 6] }
}

/// Two client sessions of the router at `ep`: a subscriber of the frames topic on one, a reliable publisher on the other.
struct FramesLink {
    tx_session: zenoh::Session,
    rx_stats: std::sync::Arc<StatsRegistry>,
    _tx_stats: std::sync::Arc<StatsRegistry>,
    sub: Subscriber<Frame>,
    publ: Publisher<Frame>,
    _rx_session: zenoh::Session,
}

impl FramesLink {
    async fn open(ep: &str, keys: &Keys) -> FramesLink {
        let rx_session = client(ep).await;
        let tx_session = client(ep).await;
        let rx_stats = StatsRegistry::new("rx", 1);
        let tx_stats = StatsRegistry::new("tx", 2);
        let sub = Subscriber::declare(&rx_session, keys, FRAMES, Delivery::All(64), &rx_stats).await.unwrap();
        let publ = Publisher::declare_with_qos(&tx_session, keys, FRAMES, rpf_proto::Qos::Reliable, &tx_stats).await.unwrap();
        assert!(publ.wait_for_subscribers(Duration::from_secs(10)).await.unwrap());
        FramesLink { tx_session, rx_stats, _tx_stats: tx_stats, sub, publ, _rx_session: rx_session }
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn malformed_payloads_are_counted_and_dropped() {
    let (_router, ep) = router();
    let keys = Keys::new(&robot("bad")).unwrap();
    let key = FRAMES.key(&keys);
    let link = FramesLink::open(&ep, &keys).await;
    let (sub, publ, tx_session, rx_stats) = (&link.sub, &link.publ, &link.tx_session, &link.rx_stats);

    let valid = rpf_proto::encode(&frame(0), 2, 0, 0).unwrap();
    let mut trailing = valid.clone();
    trailing.push(0);
    let mut flipped = valid.clone();
    *flipped.last_mut().unwrap() ^= 0x55;
    let mut version = valid.clone();
    version[4] = 9;
    let wrong_type = rpf_proto::encode(&rpf_proto::Detections::default(), 2, 0, 0).unwrap();
    let garbage: Vec<Vec<u8>> = vec![vec![], b"not an rpf message at all".to_vec(), valid[..valid.len() - 3].to_vec(), trailing, flipped, version, wrong_type];
    for seq in 0..5u64 {
        for g in &garbage {
            tx_session.put(key.clone(), g.clone()).await.unwrap();
        }
        publ.put_with_seq(&frame(seq), seq, rpf_proto::now_ns()).await.unwrap();
    }
    for want in 0..5u64 {
        let r = sub.recv_timeout(Duration::from_secs(10)).await.unwrap().expect("valid frame delivered");
        assert_eq!(r.msg, frame(want));
    }
    let counted = sub.counters().snapshot();
    assert_eq!(counted.messages, 5);
    assert_eq!(counted.decode_errors, 5 * garbage.len() as u64);
    // The same counts are what the service's stats queryable reports.
    let status = rx_stats.snapshot();
    assert_eq!(status.topics[0].decode_errors, 5 * garbage.len() as u64);
}

/// A message above `MAX_MESSAGE_BYTES` (here 80 MiB, from a session that does not limit what it sends) is
/// dropped by the router; the router and the subscriber keep going, and a large legitimate frame (a raw
/// 1920×1080 RGB image) and the next small one are delivered.
#[tokio::test(flavor = "multi_thread")]
async fn an_oversized_message_is_dropped_by_the_router_not_buffered() {
    let (_router, ep) = router();
    let keys = Keys::new(&robot("huge")).unwrap();
    let link = FramesLink::open(&ep, &keys).await;
    let (sub, publ) = (&link.sub, &link.publ);

    let big = |seq: u64, w: u32, h: u32| Frame {
        seq,
        source_index: seq,
        source: "test".into(),
        width: w,
        height: h,
        encoding: PixelEncoding::Rgb8,
        data: vec![7; (w * h * 3) as usize],
    };
    const _: () = assert!(80 << 20 > rpf_proto::session::MAX_MESSAGE_BYTES);
    publ.put_with_seq(&big(0, 5120, 5461), 0, rpf_proto::now_ns()).await.unwrap(); // 80 MiB
    publ.put_with_seq(&big(1, 1920, 1080), 1, rpf_proto::now_ns()).await.unwrap();
    publ.put_with_seq(&frame(2), 2, rpf_proto::now_ns()).await.unwrap();
    let first = sub.recv_timeout(Duration::from_secs(20)).await.unwrap().expect("the 1080p frame arrives");
    assert_eq!((first.msg.seq, first.msg.width), (1, 1920), "the oversized frame 0 was dropped");
    let next = sub.recv_timeout(Duration::from_secs(10)).await.unwrap().expect("and the next one");
    assert_eq!(next.msg, frame(2));
    assert!(sub.recv_timeout(Duration::from_millis(500)).await.unwrap().is_none(), "nothing else");
}
