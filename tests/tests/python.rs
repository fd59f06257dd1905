//! The Python examples (services/examples/python) against the real binaries: the pose consumer
//! reading what `armpose up` computes, and the Python publisher feeding the processing stages
//! in the capture stage's place. Outside CI they are skipped, with a line saying so, when
//! `python3` with the `iceoryx2` package is not there; in CI they fail.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use armpose_dataset::Dataset;
use armpose_e2e::{Proc, armpose, assert_success, bin, python_iceoryx2, repo_root};

/// Seconds the consumer waits for each pose: generous, the tests share two cores.
const POSE_TIMEOUT_S: &str = "120";

fn script(name: &str) -> PathBuf {
    let p = repo_root().join("services/examples/python").join(name);
    assert!(p.is_file(), "{} is missing", p.display());
    p
}

/// A namespace of this test alone, so that tests running at once do not see each other's topics.
fn namespace(test: &str) -> String {
    format!("pytest_{}_{test}", std::process::id())
}

/// A small synthetic dataset of the default robot.
fn synth_dataset(dir: &Path, frames: usize) -> Dataset {
    let out = armpose(&[
        "synth",
        "--frames",
        &frames.to_string(),
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_success(&out, "armpose synth");
    Dataset::open(dir).expect("the synthetic dataset opens")
}

/// A pipeline config replaying `data` in a loop in `ns`, plus `extra` TOML.
fn write_config(path: &Path, ns: &str, data: &Path, extra: &str) {
    let text = format!(
        "namespace = {ns:?}\nstatus_every = 5.0\n\n[source]\nkind = \"replay\"\ndata = {data:?}\n\
         rate_hz = 5.0\nloop = true\n\n{extra}\n",
        data = data.display().to_string()
    );
    std::fs::write(path, text).unwrap();
}

/// The processes of a test, by name; each one is ended when the test ends (SIGTERM, then SIGKILL
/// after a grace period), also when an assertion fails.
struct Procs {
    procs: Vec<Proc>,
}

impl Procs {
    fn new() -> Procs {
        Procs { procs: Vec::new() }
    }

    /// Starts `cmd` as `name`.
    fn spawn(&mut self, name: &str, cmd: &mut Command) {
        self.procs
            .push(Proc::spawn(name, cmd.env("PYTHONUNBUFFERED", "1")));
    }

    fn python(&mut self, name: &str, script_name: &str, args: &[&str]) {
        let mut cmd = Command::new("python3");
        cmd.arg(script(script_name)).args(args);
        self.spawn(name, &mut cmd);
    }

    /// Waits for `name` to end by itself (at most `limit`); returns whether it succeeded and its
    /// stdout.
    fn wait(&mut self, name: &str, limit: Duration) -> (bool, String) {
        let i = self.index(name);
        let p = &mut self.procs[i];
        let status = p.wait_exit(limit);
        if status.is_none() {
            eprintln!("{name} did not end within {limit:?}");
        }
        (status.is_some_and(|s| s.success()), p.out().join("\n"))
    }

    /// The process started as `name`.
    fn get(&self, name: &str) -> &Proc {
        &self.procs[self.index(name)]
    }

    fn index(&self, name: &str) -> usize {
        self.procs
            .iter()
            .position(|p| p.what() == name)
            .unwrap_or_else(|| panic!("no process {name}"))
    }

    /// The end of every process's output, for failure messages.
    fn logs(&self) -> String {
        self.procs.iter().map(Proc::tail).collect()
    }
}

/// One line of pose_consumer.py.
#[derive(Debug)]
struct PoseLine {
    seq: u64,
    joints: usize,
    latency_ms: f64,
    corrected: Vec<f64>,
}

/// The value after `key` in a line of `key value` words.
fn after<'a>(line: &'a str, key: &str) -> &'a str {
    let mut words = line.split_whitespace();
    words
        .find(|w| *w == key)
        .and_then(|_| words.next())
        .unwrap_or_else(|| panic!("no {key:?} in {line:?}"))
}

fn pose_lines(stdout: &str) -> Vec<PoseLine> {
    stdout
        .lines()
        .filter(|l| l.starts_with("pose seq "))
        .map(|l| {
            let list = l
                .split_once('[')
                .and_then(|(_, r)| r.split_once(']'))
                .unwrap_or_else(|| panic!("no corrected angles in {l:?}"))
                .0;
            PoseLine {
                seq: after(l, "seq").parse().unwrap(),
                joints: after(l, "joints").parse().unwrap(),
                latency_ms: after(l, "latency").parse().unwrap(),
                corrected: list
                    .split(", ")
                    .filter(|w| *w != "...")
                    .map(|w| w.parse().unwrap_or(f64::NAN))
                    .collect(),
            }
        })
        .collect()
}

/// Checks the consumer's poses: `count` of them, increasing seq, the default robot's joints
/// (named as the robot names them), finite angles, a plausible latency.
fn check_poses(stdout: &str, count: usize, logs: &str) -> Vec<PoseLine> {
    let robot = armpose_models::default_robot().unwrap();
    let first: Vec<&str> = robot.actuated_names().into_iter().take(4).collect();
    let named = format!("names [{}, ...]", first.join(", "));
    assert!(
        stdout
            .lines()
            .filter(|l| l.starts_with("pose seq "))
            .all(|l| l.ends_with(&named)),
        "every pose names its first joints ({named}):\n{stdout}"
    );
    let poses = pose_lines(stdout);
    assert_eq!(poses.len(), count, "pose lines:\n{stdout}\nlogs:\n{logs}");
    for w in poses.windows(2) {
        assert!(w[1].seq > w[0].seq, "seq not increasing: {poses:?}");
    }
    for p in &poses {
        assert_eq!(p.joints, robot.actuated.len(), "{p:?}");
        assert_eq!(
            p.joints, 24,
            "the default robot has 24 actuated joints: {p:?}"
        );
        assert_eq!(p.corrected.len(), 4, "{p:?}");
        assert!(
            p.corrected.iter().all(|a| a.is_finite() && a.abs() < 10.0),
            "implausible angles: {p:?}"
        );
        assert!(
            (0.0..60_000.0).contains(&p.latency_ms),
            "implausible capture-to-receive latency: {p:?}"
        );
    }
    poses
}

/// Runs `armpose up` on `config` and the Python pose consumer until it has `count` poses, and
/// checks them; returns the processes (still running) for more checks.
fn up_and_consume(config: &Path, ns: &str, count: usize) -> Procs {
    let mut procs = Procs::new();
    procs.spawn(
        "up",
        Command::new(bin("armpose")).args([
            "up",
            "--config",
            config.to_str().unwrap(),
            "--seconds",
            "600",
        ]),
    );
    let n = count.to_string();
    procs.python(
        "consumer",
        "pose_consumer.py",
        &[
            "--namespace",
            ns,
            "--count",
            &n,
            "--timeout",
            POSE_TIMEOUT_S,
        ],
    );
    let (ok, stdout) = procs.wait("consumer", Duration::from_secs(300));
    assert!(ok, "pose_consumer.py failed:\n{}", procs.logs());
    check_poses(&stdout, count, &procs.logs());
    procs
}

#[test]
fn message_layouts_match_the_rust_structs() {
    if !python_iceoryx2() {
        return;
    }
    let out = Command::new("python3")
        .arg(script("armpose_messages.py"))
        .output()
        .unwrap();
    assert_success(&out, "python3 armpose_messages.py");
    let stdout = String::from_utf8_lossy(&out.stdout);
    // The sizes of the Rust structs (repr(C)); opening a service with another size fails anyway.
    use std::mem::size_of;
    for (name, size) in [
        (
            "armpose::FrameMeta",
            size_of::<armpose_messages::FrameMeta>(),
        ),
        (
            "armpose::DepthHeader",
            size_of::<armpose_messages::DepthHeader>(),
        ),
        (
            "armpose::EncoderReading",
            size_of::<armpose_messages::EncoderReading>(),
        ),
        ("armpose::Pose", size_of::<armpose_messages::Pose>()),
        ("armpose::Truth", size_of::<armpose_messages::Truth>()),
        (
            "armpose::RobotInfo",
            size_of::<armpose_messages::RobotInfo>(),
        ),
    ] {
        let line = stdout
            .lines()
            .find(|l| l.split_whitespace().next() == Some(name))
            .unwrap_or_else(|| panic!("no {name} in:\n{stdout}"));
        assert_eq!(after(line, "size"), size.to_string(), "{line}");
    }
    assert!(stdout.contains("layout matches"), "{stdout}");
}

#[test]
fn python_consumer_reads_the_poses_of_armpose_up() {
    if !python_iceoryx2() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("ds");
    synth_dataset(&data, 20);
    let ns = namespace("up");
    let config = tmp.path().join("pipeline.toml");
    write_config(&config, &ns, &data, "");

    let _procs = up_and_consume(&config, &ns, 5);
}

#[test]
fn python_publisher_feeds_the_processing_stages() {
    if !python_iceoryx2() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("ds");
    let ds = synth_dataset(&data, 20);
    let robot = armpose_models::default_robot().unwrap();
    let ns = namespace("publisher");

    let mut procs = Procs::new();
    for stage in ["classify", "vote", "kinematics"] {
        procs.spawn(
            stage,
            Command::new(bin(&format!("armpose-{stage}"))).args(["--namespace", &ns]),
        );
    }
    // Rust subscribers check what the Python publisher wrote: encoder values and depth pixels.
    for topic in ["encoders", "depth"] {
        procs.spawn(
            &format!("echo-{topic}"),
            Command::new(bin("armpose")).args([
                "echo",
                topic,
                "--namespace",
                &ns,
                "--count",
                "3",
                "--seconds",
                "180",
            ]),
        );
    }
    procs.python(
        "consumer",
        "pose_consumer.py",
        &[
            "--namespace",
            &ns,
            "--count",
            "3",
            "--timeout",
            POSE_TIMEOUT_S,
        ],
    );
    procs.python(
        "publisher",
        "publish_dataset.py",
        &[
            "--data",
            data.to_str().unwrap(),
            "--namespace",
            &ns,
            "--rate",
            "5",
            "--loop",
        ],
    );

    let (ok, stdout) = procs.wait("consumer", Duration::from_secs(300));
    assert!(ok, "pose_consumer.py failed:\n{}", procs.logs());
    check_poses(&stdout, 3, &procs.logs());

    // Encoders: the dataset's values, in the robot's actuated (URDF) order.
    let (ok, enc) = procs.wait("echo-encoders", Duration::from_secs(200));
    assert!(ok, "armpose echo encoders failed:\n{}", procs.logs());
    let names = robot.actuated_names();
    let lines: Vec<&str> = enc
        .lines()
        .filter(|l| l.starts_with("encoders seq "))
        .collect();
    assert_eq!(lines.len(), 3, "{enc}");
    for l in lines {
        let seq: usize = after(l, "seq").parse().unwrap();
        assert_eq!(after(l, "joints"), names.len().to_string(), "{l}");
        let rec = &ds.records()[seq % ds.len()];
        let got: Vec<f64> = l
            .split_once('[')
            .and_then(|(_, r)| r.split_once(']'))
            .unwrap()
            .0
            .split(", ")
            .map(|v| v.parse().unwrap())
            .collect();
        assert_eq!(got.len(), 4, "{l}");
        for (k, v) in got.iter().enumerate() {
            let want = rec.encoders[names[k]];
            assert!(
                (v - want).abs() < 1e-12,
                "encoder {} of reading {seq}: {v}, the dataset says {want} ({l})",
                names[k]
            );
        }
    }

    // Depth: the frame's size and its share of valid pixels, as the Rust reader decodes it.
    let (ok, depth) = procs.wait("echo-depth", Duration::from_secs(200));
    assert!(ok, "armpose echo depth failed:\n{}", procs.logs());
    let m = ds.manifest();
    let lines: Vec<&str> = depth
        .lines()
        .filter(|l| l.starts_with("depth seq "))
        .collect();
    assert_eq!(lines.len(), 3, "{depth}");
    for l in lines {
        let seq: usize = after(l, "seq").parse().unwrap();
        let f = ds.frame(seq % ds.len()).unwrap();
        let valid = f.depth_mm.iter().filter(|&&d| d > 0).count();
        let want = format!("{:.1}%", 100.0 * valid as f64 / f.depth_mm.len() as f64);
        // "depth seq N WxH valid P% age A ms"
        assert_eq!(
            l.split_whitespace().nth(3),
            Some(format!("{}x{}", m.camera.width, m.camera.height).as_str()),
            "{l}"
        );
        assert_eq!(after(l, "valid"), want, "frame {seq}: {l}");
    }
}

#[test]
fn python_publisher_as_the_capture_stage_of_armpose_up() {
    if !python_iceoryx2() {
        return;
    }
    let publisher = script("publish_dataset.py");
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&publisher).unwrap().permissions().mode();
        assert!(
            mode & 0o111 != 0,
            "{} must be executable to run as a stage (chmod +x)",
            publisher.display()
        );
    }
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("ds");
    synth_dataset(&data, 20);
    let ns = namespace("capture");
    let config = tmp.path().join("pipeline.toml");
    write_config(
        &config,
        &ns,
        &data,
        &format!(
            "[stages.capture]\nexec = {:?}\n",
            publisher.display().to_string()
        ),
    );

    let procs = up_and_consume(&config, &ns, 3);
    assert!(
        procs.get("up").err_has("PNG decoder"),
        "the capture stage is not the Python publisher:\n{}",
        procs.logs()
    );
}
