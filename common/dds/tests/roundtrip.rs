//! A sink's messages over DDS to a second participant's raw readers, byte for byte, on the
//! loopback interface of a private network namespace.

use std::net::{IpAddr, Ipv4Addr};
use std::time::{Duration, Instant};

use armpose_dds::{DdsOptions, GraphEvent, OfferedTopic, Participant, RawReader, ReaderQos, netns};
use armpose_ros2::RosMessage;
use armpose_ros2::cdr;
use armpose_ros2::msg::{Header, Image, JointState, StringMsg, Time};
use armpose_ros2::write::Channel;

const JOINTS: &str = "/armpose/test/joint_states";
const IMAGE: &str = "/armpose/test/depth";
const LATCHED: &str = "/armpose/test/description";
/// Frames each reader must receive.
const FRAMES: usize = 5;

fn options() -> DdsOptions {
    DdsOptions {
        domain_id: 0,
        interfaces: vec![IpAddr::V4(Ipv4Addr::LOCALHOST)],
    }
}

/// Waits up to `secs` for `done`, calling `step` in between.
fn wait_for(secs: u64, what: &str, mut step: impl FnMut() -> bool) {
    let start = Instant::now();
    while !step() {
        assert!(
            start.elapsed() < Duration::from_secs(secs),
            "no {what} after {secs} s"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn frame(i: u32) -> (JointState, Image) {
    let header = Header {
        stamp: Time {
            sec: 1_700_000_000 + i as i32,
            nanosec: i,
        },
        frame_id: "camera".into(),
    };
    let joints = JointState {
        header: header.clone(),
        name: vec!["shoulder".into(), "elbow".into()],
        position: vec![0.25 * f64::from(i), -1.5],
        ..Default::default()
    };
    let (w, h) = (640u32, 480u32);
    let data: Vec<u8> = (0..w * h)
        .flat_map(|p| ((p + i * 7) as u16 % 4000).to_le_bytes())
        .collect();
    let image = Image {
        header,
        height: h,
        width: w,
        encoding: "16UC1".into(),
        is_bigendian: 0,
        step: 2 * w,
        data,
    };
    (joints, image)
}

/// What a reader gets of `cdr`: the same bytes, with the zero padding to a multiple of 4 that an
/// RTPS DATA submessage carries when the length is not one already.
fn padded(mut cdr: Vec<u8>) -> Vec<u8> {
    while !cdr.len().is_multiple_of(4) {
        cdr.push(0);
    }
    cdr
}

fn drain(reader: &mut RawReader, into: &mut Vec<Vec<u8>>) {
    while let Some(s) = reader.take().unwrap() {
        into.push(s);
    }
}

#[test]
fn a_sink_s_messages_reach_a_raw_reader_byte_for_byte() {
    if !netns::in_private_network("a_sink_s_messages_reach_a_raw_reader_byte_for_byte") {
        return;
    }
    let mut publisher = Participant::new(&options(), "armpose_test_publisher").unwrap();
    let mut subscriber = Participant::new(&options(), "/armpose/test_subscriber").unwrap();
    let mut sink = publisher.sink();
    let mut joints = Channel::<JointState>::add(&mut sink, JOINTS, false).unwrap();
    let mut images = Channel::<Image>::add(&mut sink, IMAGE, false).unwrap();
    let mut latched = Channel::<StringMsg>::add(&mut sink, LATCHED, true).unwrap();
    let description = StringMsg {
        data: "<robot name=\"r\"/>".into(),
    };
    // before any reader exists: a late reader gets it all the same
    latched.write(&mut sink, &description, 1).unwrap();

    // the subscriber sees the three writers, with what they offer
    let mut offered = Vec::new();
    wait_for(15, "discovery of the three writers", || {
        offered = subscriber.offered();
        [JOINTS, IMAGE, LATCHED]
            .iter()
            .all(|t| offered.iter().any(|o| o.topic == *t))
    });
    // a participant's own writers are not offered to it
    assert!(
        publisher
            .offered()
            .iter()
            .all(|o| !o.topic.starts_with("/armpose/test/")),
        "{:?}",
        publisher.offered()
    );
    let offer = |topic: &str| -> OfferedTopic {
        offered
            .iter()
            .find(|o| o.topic == topic)
            .unwrap_or_else(|| panic!("{topic} not among {offered:?}"))
            .clone()
    };
    assert_eq!(
        offer(JOINTS),
        OfferedTopic {
            topic: JOINTS.into(),
            ros_type: "sensor_msgs/msg/JointState".into(),
            reliable: true,
            transient_local: false,
        }
    );
    assert_eq!(offer(IMAGE).ros_type, "sensor_msgs/msg/Image");
    assert!(offer(LATCHED).transient_local && offer(LATCHED).reliable);
    let found: Vec<GraphEvent> = subscriber.events();
    for topic in [JOINTS, IMAGE, LATCHED] {
        assert!(
            found
                .iter()
                .any(|e| matches!(e, GraphEvent::WriterFound(o) if o.topic == topic)),
            "no WriterFound for {topic} in {found:?}"
        );
    }

    let mut rj = subscriber
        .reader(
            JOINTS,
            JointState::NAME,
            ReaderQos::matching(&offer(JOINTS), 10),
        )
        .unwrap();
    let mut ri = subscriber
        .reader(IMAGE, Image::NAME, ReaderQos::matching(&offer(IMAGE), 10))
        .unwrap();
    // a best-effort reader of a reliable writer
    let best_effort = ReaderQos {
        reliable: false,
        ..ReaderQos::matching(&offer(IMAGE), 10)
    };
    let mut ri_best_effort = subscriber.reader(IMAGE, Image::NAME, best_effort).unwrap();
    let mut rl = subscriber
        .reader(
            LATCHED,
            StringMsg::NAME,
            ReaderQos::matching(&offer(LATCHED), 1),
        )
        .unwrap();
    // asking for more than the writer offers: no data, a QoS mismatch reported
    let too_much = ReaderQos {
        transient_local: true,
        ..ReaderQos::matching(&offer(JOINTS), 1)
    };
    let _unmatched = subscriber
        .reader(JOINTS, JointState::NAME, too_much)
        .unwrap();

    let mut sent_joints = Vec::new();
    let mut sent_images = Vec::new();
    let (mut got_joints, mut got_images, mut got_best_effort, mut got_latched) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut i = 0u32;
    let mut events = Vec::new();
    wait_for(30, "frames at every reader", || {
        let (j, im) = frame(i);
        let t = u64::from(i) * 1_000_000_000;
        sent_joints.push(cdr::encode(&j).unwrap());
        sent_images.push(cdr::encode(&im).unwrap());
        joints.write(&mut sink, &j, t).unwrap();
        images.write(&mut sink, &im, t).unwrap();
        i += 1;
        std::thread::sleep(Duration::from_millis(50));
        drain(&mut rj, &mut got_joints);
        drain(&mut ri, &mut got_images);
        drain(&mut ri_best_effort, &mut got_best_effort);
        drain(&mut rl, &mut got_latched);
        events.extend(subscriber.events());
        got_joints.len() >= FRAMES
            && got_images.len() >= FRAMES
            && got_best_effort.len() >= FRAMES
            && !got_latched.is_empty()
    });
    println!(
        "sent {i} frames; received {} joint states, {} images, {} best effort; {} dropped by the \
         sink",
        got_joints.len(),
        got_images.len(),
        got_best_effort.len(),
        sink.dropped()
    );
    // each sample is one that was sent, in the order sent, byte for byte
    for (got, sent, what) in [
        (&got_joints, &sent_joints, "joint states"),
        (&got_images, &sent_images, "images"),
        (&got_best_effort, &sent_images, "best-effort images"),
    ] {
        let mut at = 0;
        for g in got {
            let k = sent[at..].iter().position(|s| s == g).unwrap_or_else(|| {
                panic!("{what}: a sample that was not sent ({} bytes)", g.len())
            });
            at += k + 1;
        }
    }
    // the encapsulation header, 48 bytes of header, size and encoding, then the pixels
    assert_eq!(got_images[0].len(), 4 + 48 + 640 * 480 * 2);
    // 26 bytes sent, 28 received: the padding
    let description_cdr = cdr::encode(&description).unwrap();
    assert_eq!(description_cdr.len(), 26);
    assert_eq!(got_latched, vec![padded(description_cdr)]);
    // JointState and 16UC1 images come to multiples of 4: what arrives is exactly what was sent
    assert!(
        sent_joints
            .iter()
            .chain(&sent_images)
            .all(|s| s.len().is_multiple_of(4))
    );
    let js: JointState = cdr::decode(&got_joints[0], JOINTS).unwrap();
    assert_eq!(js.name, ["shoulder", "elbow"]);
    wait_for(10, "the QoS mismatch", || {
        events.extend(subscriber.events());
        events.iter().any(|e| {
            matches!(e, GraphEvent::QosMismatch { topic, what }
                if topic == JOINTS && what.contains("transient-local") && what.contains("(Durability)"))
        })
    });

    // the publisher leaves: its writers are lost, by name
    drop(sink);
    drop(publisher);
    let mut lost = Vec::new();
    wait_for(15, "the writers' loss", || {
        lost.extend(subscriber.events().into_iter().filter_map(|e| match e {
            GraphEvent::WriterLost { topic } => Some(topic),
            _ => None,
        }));
        [JOINTS, IMAGE, LATCHED]
            .iter()
            .all(|t| lost.iter().any(|l| l.as_deref() == Some(*t)))
    });
    assert!(
        subscriber
            .offered()
            .iter()
            .all(|o| !o.topic.starts_with("/armpose/test/")),
        "{:?}",
        subscriber.offered()
    );
}
