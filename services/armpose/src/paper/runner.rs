//! The steps of a paper run: each one `armpose` subcommand in a child process, with its time and
//! peak memory recorded, and skipped on a re-run when its record says it finished.

use std::ffi::OsString;
use std::fs::File;
use std::io::{BufRead, BufReader};
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::time::Instant;

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};

/// What one finished step took.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StepRecord {
    /// The step's name, also its record's and log's file stem.
    pub name: String,
    /// The `armpose` arguments it ran with.
    pub args: Vec<String>,
    /// Wall time, seconds.
    pub wall_s: f64,
    /// Peak resident memory of the child process, MB.
    pub max_rss_mb: f64,
    /// True when this run found the step done and did not run it again.
    #[serde(skip_deserializing)]
    pub reused: bool,
}

/// Runs steps one after another under a run folder.
pub struct Runner {
    exe: PathBuf,
    out: PathBuf,
    threads: Option<usize>,
    fresh: bool,
    records: Vec<StepRecord>,
}

impl Runner {
    /// Steps of this executable writing their records and logs under `out`/steps; `fresh` runs
    /// every step, also those done before.
    pub fn new(out: &Path, threads: Option<usize>, fresh: bool) -> anyhow::Result<Self> {
        let exe = std::env::current_exe().context("finding the armpose executable")?;
        let steps = out.join("steps");
        std::fs::create_dir_all(&steps).with_context(|| format!("creating {}", steps.display()))?;
        Ok(Runner {
            exe,
            out: out.to_path_buf(),
            threads,
            fresh,
            records: Vec::new(),
        })
    }

    /// Every step run or reused so far, in order.
    pub fn records(&self) -> &[StepRecord] {
        &self.records
    }

    /// Runs `armpose ARGS` as step `name`, unless a record says it ran with the same arguments
    /// before and `product` exists.
    pub fn step(&mut self, name: &str, args: &[OsString], product: &Path) -> anyhow::Result<()> {
        if self.records.iter().any(|r| r.name == name) {
            // The same step again in this run (a forest two figures share).
            return Ok(());
        }
        let record_path = self.out.join("steps").join(format!("{name}.json"));
        let arg_strings: Vec<String> = args
            .iter()
            .map(|a| a.to_string_lossy().into_owned())
            .collect();
        if !self.fresh
            && product.exists()
            && let Ok(text) = std::fs::read_to_string(&record_path)
            && let Ok(mut rec) = serde_json::from_str::<StepRecord>(&text)
            && rec.args == arg_strings
        {
            rec.reused = true;
            eprintln!("  {name}: done before ({:.0} s), reused", rec.wall_s);
            self.records.push(rec);
            return Ok(());
        }
        let _ = std::fs::remove_file(&record_path);
        let log_path = self.out.join("steps").join(format!("{name}.log"));
        let log =
            File::create(&log_path).with_context(|| format!("creating {}", log_path.display()))?;
        let mut cmd = Command::new(&self.exe);
        if let Some(n) = self.threads {
            cmd.arg("--threads").arg(n.to_string());
        }
        cmd.args(args)
            .stdin(Stdio::null())
            .stdout(log.try_clone()?)
            .stderr(log);
        eprint!("  {name} ...");
        let t0 = Instant::now();
        let child = cmd
            .spawn()
            .with_context(|| format!("starting {}", self.exe.display()))?;
        let (status, max_rss_kb) =
            wait_with_rusage(child.id()).with_context(|| format!("waiting for step {name}"))?;
        let wall_s = t0.elapsed().as_secs_f64();
        if !status.success() {
            eprintln!(" failed");
            bail!(
                "step {name} ({} {}) failed ({}); the end of its log {}:\n{}",
                self.exe.display(),
                args.iter()
                    .map(|a| a.to_string_lossy())
                    .collect::<Vec<_>>()
                    .join(" "),
                describe(status),
                log_path.display(),
                tail(&log_path, 12)
            );
        }
        let rec = StepRecord {
            name: name.to_string(),
            args: arg_strings,
            wall_s,
            max_rss_mb: max_rss_kb as f64 / 1024.0,
            reused: false,
        };
        eprintln!(" {wall_s:.1} s, {:.0} MB", rec.max_rss_mb);
        std::fs::write(&record_path, serde_json::to_string_pretty(&rec)?)
            .with_context(|| format!("writing {}", record_path.display()))?;
        self.records.push(rec);
        Ok(())
    }
}

/// Waits for child `pid` and returns its exit status and peak resident set size (kB).
fn wait_with_rusage(pid: u32) -> std::io::Result<(ExitStatus, i64)> {
    let mut status = 0i32;
    // SAFETY: a zeroed rusage is a valid value for wait4 to fill.
    let mut usage: nix::libc::rusage = unsafe { std::mem::zeroed() };
    loop {
        // SAFETY: `pid` is our own child, not yet waited for (std's Child is dropped unwaited);
        // status and usage point to live locals.
        let r = unsafe { nix::libc::wait4(pid as nix::libc::pid_t, &mut status, 0, &mut usage) };
        if r == pid as nix::libc::pid_t {
            return Ok((ExitStatus::from_raw(status), usage.ru_maxrss));
        }
        let e = std::io::Error::last_os_error();
        if e.kind() != std::io::ErrorKind::Interrupted {
            return Err(e);
        }
    }
}

/// "exit 2" or "killed by signal 9".
fn describe(status: ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => status.to_string(),
    }
}

/// The last `n` lines of a log file, indented.
fn tail(path: &Path, n: usize) -> String {
    let Ok(f) = File::open(path) else {
        return String::new();
    };
    let lines: Vec<String> = BufReader::new(f).lines().map_while(Result::ok).collect();
    lines[lines.len().saturating_sub(n)..]
        .iter()
        .map(|l| format!("    {l}"))
        .collect::<Vec<_>>()
        .join("\n")
}
