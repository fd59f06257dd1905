//! The set on a ROS 2 graph that spans two hosts: a robot PC and a compute host joined by a
//! network link, discovery by multicast on that link, as ROS 2's DDS layers do by default.
//!
//! The two hosts are network namespaces (`ip netns add`, named with the test's pid) joined by a
//! veth pair: the robot PC has 10.231.1.1/24, the compute host 10.231.1.2/24, each with its
//! loopback up and the multicast range (224.0.0.0/4) routed onto its end of the link. On the robot
//! PC a Cyclone DDS peer (tests/python/dds_peer.py) plays a camera driver and an arm driver from a
//! recording, on that interface alone and with multicast discovery (no unicast peers); on the
//! compute host `armpose up` runs with `[source] kind = "ros2"`, `[ros2] interfaces = [the compute
//! host's address]` and `publish = true`; a second Cyclone DDS peer on the robot PC takes the
//! corrected joint states back from `/armpose/joint_states`. Whatever the two sides exchange
//! crosses the link: the test checks its byte counters too.
//!
//! Discovery can only be multicast here: Cyclone DDS has no peers to ask, and rustdds's unicast
//! discovery goes to 127.0.0.1 (the compute host's own loopback). With Cyclone DDS's multicast
//! off (`<AllowMulticast>false</AllowMulticast>`) the drivers find no reader and fail. Both
//! implementations choose their multicast interface themselves (rustdds: the `[ros2]` interface,
//! which must have the MULTICAST flag; a veth has it), so the route is for other senders; the
//! test passes without it too.
//!
//! Nothing here can reach a real network. The test first re-runs itself in a network namespace of
//! its own (`unshare -n`, [`in_private_network`]) that holds only its loopback interface; the two
//! hosts are made inside that one, and the link joins only them, with addresses that exist
//! nowhere else and no default route. The hosts' names live in a mount namespace of this test's
//! own (a tmpfs over `/run/netns`), so that the machine's `ip netns list` never shows them and a
//! test killed outright leaves nothing behind: when its last process ends, the hosts and the link
//! go with it. Otherwise a guard deletes both hosts when the test ends, also when it fails.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use armpose_e2e::live::{FPS, peer, sequence};
use armpose_e2e::netns::in_private_network;
use armpose_e2e::pipeline::{Namespace, write_config};
use armpose_e2e::{Proc, assert_success, bin, python_cyclonedds};

/// Images per run: 5 s of a camera.
const FRAMES: usize = 150;
/// The share of the images that must come back posed.
const MIN_SHARE: f64 = 0.9;
/// The robot PC's address on the link.
const ROBOT_IP: &str = "10.231.1.1";
/// The compute host's address on the link.
const COMPUTE_IP: &str = "10.231.1.2";
/// The link's prefix length.
const PREFIX: &str = "24";
/// The bytes of one 640 x 480 16UC1 depth image.
const IMAGE_BYTES: u64 = 640 * 480 * 2;

fn s(p: &Path) -> &str {
    p.to_str().expect("a UTF-8 path")
}

/// Runs `prog ARGS`, panicking with its output unless it succeeded; its standard output.
fn run(prog: &str, args: &[&str]) -> String {
    let out = Command::new(prog)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("running {prog}: {e}"));
    assert_success(&out, &format!("{prog} {}", args.join(" ")));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Cyclone DDS on the robot PC: the link's interface alone, multicast discovery on it (no
/// unicast peers), the receive buffer as the live tests on loopback have it.
fn robot_cyclonedds_uri() -> String {
    format!(
        "<CycloneDDS><Domain id=\"any\"><General><Interfaces>\
         <NetworkInterface address=\"{ROBOT_IP}\"/></Interfaces>\
         <AllowMulticast>true</AllowMulticast><MaxMessageSize>65500B</MaxMessageSize></General>\
         <Internal><SocketReceiveBufferSize min=\"default\" max=\"4MB\"/></Internal>\
         </Domain></CycloneDDS>"
    )
}

/// The two hosts and the link between them. Dropping it deletes both hosts (and with them the
/// link), whatever still runs in them.
struct Hosts {
    robot: String,
    compute: String,
    /// The link's end on the robot PC.
    robot_link: String,
    /// The link's end on the compute host.
    compute_link: String,
}

impl Hosts {
    /// The robot PC and the compute host, joined by a veth pair, addresses assigned, links up.
    /// To be called inside the private network namespace, on the test's own thread: the hosts'
    /// names go into a mount namespace of that thread (and of the processes it starts).
    fn new() -> Hosts {
        private_netns_names();
        let pid = std::process::id();
        let hosts = Hosts {
            robot: format!("armpose-robot-{pid}"),
            compute: format!("armpose-compute-{pid}"),
            robot_link: format!("apr{pid}"),
            compute_link: format!("apc{pid}"),
        };
        // From here on the guard deletes whatever of it was made.
        for host in [&hosts.robot, &hosts.compute] {
            run("ip", &["netns", "add", host]);
        }
        run(
            "ip",
            &[
                "link",
                "add",
                &hosts.robot_link,
                "type",
                "veth",
                "peer",
                "name",
                &hosts.compute_link,
            ],
        );
        for (host, link, ip) in [
            (&hosts.robot, &hosts.robot_link, ROBOT_IP),
            (&hosts.compute, &hosts.compute_link, COMPUTE_IP),
        ] {
            run("ip", &["link", "set", link, "netns", host]);
            run(
                "ip",
                &[
                    "-n",
                    host,
                    "addr",
                    "add",
                    &format!("{ip}/{PREFIX}"),
                    "dev",
                    link,
                ],
            );
            run("ip", &["-n", host, "link", "set", "lo", "up"]);
            run("ip", &["-n", host, "link", "set", link, "up"]);
            run(
                "ip",
                &["-n", host, "route", "add", "224.0.0.0/4", "dev", link],
            );
            let flags = link_info(host, link)["flags"].clone();
            let flags: Vec<&str> = flags
                .as_array()
                .expect("the link's flags")
                .iter()
                .filter_map(|f| f.as_str())
                .collect();
            assert!(
                flags.contains(&"MULTICAST") && flags.contains(&"UP"),
                "{link} in {host} is not up and multicast-capable: {flags:?}"
            );
        }
        hosts
    }

    /// `ip netns exec HOST`: a command to run on one of the hosts.
    fn exec(host: &str) -> Command {
        let mut cmd = Command::new("ip");
        cmd.args(["netns", "exec", host]);
        cmd
    }

    /// The bytes a host's end of the link received so far.
    fn received_bytes(host: &str, link: &str) -> u64 {
        link_info(host, link)["stats64"]["rx"]["bytes"]
            .as_u64()
            .expect("the link's receive counter")
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for host in [&self.robot, &self.compute] {
            let _ = Command::new("ip").args(["netns", "del", host]).output();
        }
    }
}

/// `ip -j -s link show LINK` on `host`: the link's flags and counters.
fn link_info(host: &str, link: &str) -> serde_json::Value {
    let text = run("ip", &["-n", host, "-j", "-s", "link", "show", link]);
    let v: serde_json::Value =
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("ip -j link show: {e}: {text}"));
    v[0].clone()
}

/// Moves this thread into a mount namespace of its own with a tmpfs over `/run/netns`, where
/// `ip netns add` puts the hosts' names: the machine's `/run/netns` is not touched, and the names
/// are gone with the last process of this namespace. Mount propagation is made private first, so
/// that the tmpfs is not propagated to the machine's mount namespace.
fn private_netns_names() {
    nix::sched::unshare(nix::sched::CloneFlags::CLONE_NEWNS)
        .expect("a mount namespace of the test's own (unshare CLONE_NEWNS)");
    run("mount", &["--make-rprivate", "/"]);
    std::fs::create_dir_all("/run/netns").expect("/run/netns");
    run(
        "mount",
        &[
            "-t",
            "tmpfs",
            "-o",
            "size=1m,mode=0755",
            "armpose-test-netns",
            "/run/netns",
        ],
    );
}

/// The dataset's images' stamps in the recording (`armpose export` starts them at
/// 1 700 000 000 s) and the robot's joint names (those its encoders record).
fn stamps_and_joints(ds: &Path) -> (BTreeSet<u64>, BTreeSet<String>) {
    let text = std::fs::read_to_string(ds.join("frames.jsonl")).unwrap();
    let mut stamps = BTreeSet::new();
    let mut joints = BTreeSet::new();
    for l in text.lines() {
        let v: serde_json::Value = serde_json::from_str(l).unwrap();
        let t = v["timestamp_s"].as_f64().unwrap();
        stamps.insert(1_700_000_000_000_000_000u64 + (t * 1e9).round() as u64);
        joints = v["encoders"]
            .as_object()
            .expect("the frame's encoders")
            .keys()
            .cloned()
            .collect();
    }
    (stamps, joints)
}

/// The joint states the listener took: per image stamp, when it arrived (ns); asserts that each
/// names every joint of the robot once, and nothing else, with finite positions.
fn poses_of(listened: &Path, joints: &BTreeSet<String>) -> BTreeMap<u64, u64> {
    let text = std::fs::read_to_string(listened).unwrap_or_default();
    let mut out = BTreeMap::new();
    for l in text.lines() {
        let v: serde_json::Value = serde_json::from_str(l).unwrap();
        if v["topic"] != "/armpose/joint_states" {
            continue;
        }
        let names: Vec<String> = v["names"]
            .as_array()
            .unwrap()
            .iter()
            .map(|n| n.as_str().unwrap().to_string())
            .collect();
        let named: BTreeSet<String> = names.iter().cloned().collect();
        assert!(
            named.len() == names.len() && &named == joints,
            "a pose that does not name the robot's joints: {names:?}, the robot's: {joints:?}"
        );
        let position = v["position"].as_array().unwrap();
        assert!(
            position.len() == names.len()
                && position
                    .iter()
                    .all(|p| p.as_f64().is_some_and(f64::is_finite)),
            "a pose with {} positions for {} joints (or one not finite): {position:?}",
            position.len(),
            names.len()
        );
        out.insert(
            v["stamp_ns"].as_u64().unwrap(),
            v["received_ns"].as_u64().unwrap(),
        );
    }
    out
}

/// When the driver sent each image (ns), by its stamp.
fn sent_of(sent: &Path) -> BTreeMap<u64, u64> {
    let text = std::fs::read_to_string(sent).unwrap_or_default();
    text.lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            (
                v["stamp_ns"].as_u64().unwrap(),
                v["sent_ns"].as_u64().unwrap(),
            )
        })
        .collect()
}

/// The `q` quantile of `v` (sorted here), nearest rank.
fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

#[test]
fn a_robot_pc_and_a_compute_host_on_a_link_get_a_pose_for_the_images() {
    if !in_private_network("a_robot_pc_and_a_compute_host_on_a_link_get_a_pose_for_the_images")
        || !python_cyclonedds()
    {
        return;
    }
    // The binaries first (the helper builds them on first use), so that the times below are
    // the test's own.
    let armpose_bin = bin("armpose");
    let t0 = Instant::now();
    let dir = tempfile::tempdir().unwrap();
    let (ds, mcap) = sequence(dir.path(), FRAMES);
    let (stamps, joints) = stamps_and_joints(&ds);
    assert_eq!(stamps.len(), FRAMES, "the dataset's frames");
    let made = t0.elapsed();

    // Declared first, dropped last: the processes below end before their hosts are deleted.
    let hosts = Hosts::new();
    let ns = Namespace::new("two_hosts");
    let cfg = write_config(
        dir.path(),
        "compute.toml",
        ns.as_str(),
        &format!(
            "[source]\nkind = \"ros2\"\n\n[ros2]\ninterfaces = [\"{COMPUTE_IP}\"]\npublish = true\n\n\
             [stages.classify]\nargs = [\"--stride\", \"2\", \"--max-stride\", \"4\", \"--budget-ms\", \"25\"]\n"
        ),
    );
    let peer = peer();
    let uri = robot_cyclonedds_uri();
    let listened = dir.path().join("listened.jsonl");
    let sent = dir.path().join("sent.jsonl");
    let received_before = Hosts::received_bytes(&hosts.compute, &hosts.compute_link);

    let mut listener = Proc::spawn(
        "the robot PC's listener",
        Hosts::exec(&hosts.robot)
            .env("CYCLONEDDS_URI", &uri)
            .arg("python3")
            .arg(&peer)
            .args([
                "listen",
                s(&listened),
                "--topic",
                "/armpose/joint_states",
                "--seconds",
                "75",
                "--idle",
                "6",
            ]),
    );
    let mut up = Proc::spawn(
        "armpose up on the compute host",
        Hosts::exec(&hosts.compute)
            .arg(&armpose_bin)
            .args(["up", "--config", s(&cfg)]),
    );
    let started = Instant::now();
    let mut driver = Proc::spawn(
        "the robot PC's drivers",
        Hosts::exec(&hosts.robot)
            .env("CYCLONEDDS_URI", &uri)
            .arg("python3")
            .arg(&peer)
            .args([
                "drive",
                s(&mcap),
                "--rate",
                FPS,
                "--joint-factor",
                "5",
                "--shuffle",
                "--settle",
                "4",
                "--match-timeout",
                "40",
                "--sent",
                s(&sent),
            ]),
    );
    let drove = driver.wait_exit(Duration::from_secs(60));
    assert!(
        drove.is_some_and(|s| s.success()),
        "the drivers on the robot PC failed or did not end ({drove:?}): did the set's reader on \
         the compute host discover them over the link?\n{}\n{}",
        driver.tail(),
        up.tail()
    );
    let listened_to_end = listener.wait_exit(Duration::from_secs(80));
    let served = started.elapsed();
    let log = up.err();
    up.stop(Duration::from_secs(10));
    assert!(
        listened_to_end.is_some(),
        "the listener did not end: {}",
        listener.tail()
    );
    let crossed = Hosts::received_bytes(&hosts.compute, &hosts.compute_link) - received_before;
    let returned = Hosts::received_bytes(&hosts.robot, &hosts.robot_link);

    let poses = poses_of(&listened, &joints);
    let posed: BTreeSet<u64> = poses.keys().copied().collect();
    let share = posed.intersection(&stamps).count() as f64 / stamps.len() as f64;
    let sent = sent_of(&sent);
    let mut latency_ms: Vec<f64> = poses
        .iter()
        .filter_map(|(stamp, got)| Some((*got as f64 - *sent.get(stamp)? as f64) / 1e6))
        .collect();
    eprintln!(
        "two hosts: {} of {} images posed ({:.1} %); a pose reached the robot PC {:.1} ms (p50), \
         {:.1} ms (p99) after the driver sent its image; the link carried {:.1} MB to the compute host and \
         {:.1} MB back; sequence made in {:.1} s, the set served in {:.1} s, {:.1} s in all",
        posed.len(),
        stamps.len(),
        100.0 * share,
        if latency_ms.is_empty() {
            f64::NAN
        } else {
            quantile(&mut latency_ms, 0.5)
        },
        if latency_ms.is_empty() {
            f64::NAN
        } else {
            quantile(&mut latency_ms, 0.99)
        },
        crossed as f64 / 1e6,
        returned as f64 / 1e6,
        made.as_secs_f64(),
        served.as_secs_f64(),
        t0.elapsed().as_secs_f64()
    );
    let missed: Vec<usize> = stamps
        .iter()
        .enumerate()
        .filter(|(_, t)| !posed.contains(t))
        .map(|(i, _)| i)
        .collect();
    eprintln!("two hosts: the images without a pose: {missed:?}");
    assert!(
        posed.is_subset(&stamps),
        "poses stamped with no image's stamp: {:?}",
        posed.difference(&stamps).take(5).collect::<Vec<_>>()
    );
    assert!(
        share >= MIN_SHARE,
        "only {:.0} % of the images got a pose back on the robot PC (at least {:.0} % expected)\n\
         {}\n{}",
        100.0 * share,
        100.0 * MIN_SHARE,
        listener.tail(),
        log.join("\n")
    );
    assert!(
        crossed >= (MIN_SHARE * FRAMES as f64) as u64 * IMAGE_BYTES,
        "the link carried {crossed} bytes to the compute host: less than the images posed"
    );
}
