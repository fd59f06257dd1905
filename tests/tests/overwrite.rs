//! Nothing a user made is replaced without asking: every command that writes a file or a folder
//! refuses an existing one, naming it and `--overwrite`, and leaves it as it was; with
//! `--overwrite` it writes.

use std::path::Path;

use armpose_e2e::{armpose, assert_success};

/// What the user had at a path, before and after a refused command.
const MINE: &[u8] = b"the user's own file";

/// Runs `armpose ARGS` over the existing `target`: it must fail naming `target` and
/// `--overwrite`, and leave the file's bytes alone; then again with `--overwrite`, it must succeed.
fn refuses_then_overwrites(args: &[&str], target: &Path, mine: &Path) {
    let what = args[0];
    let out = armpose(args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success(),
        "{what} replaced an existing {}",
        target.display()
    );
    assert!(
        err.contains(&target.display().to_string()) && err.contains("--overwrite"),
        "{what}'s refusal names neither the path nor --overwrite:\n{err}"
    );
    assert_eq!(
        std::fs::read(mine).unwrap(),
        MINE,
        "{what} touched the user's file"
    );
    let mut forced = args.to_vec();
    forced.push("--overwrite");
    assert_success(&armpose(&forced), &format!("{what} --overwrite"));
    assert_ne!(
        std::fs::read(mine).ok().as_deref(),
        Some(MINE),
        "{what} --overwrite wrote nothing"
    );
}

#[test]
fn every_writing_command_refuses_an_existing_output_without_overwrite() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name);
    let ds = p("ds");
    let s = |x: &Path| x.to_str().unwrap().to_string();
    let ds_s = s(&ds);
    assert_success(
        &armpose(&[
            "synth", "--frames", "3", "--size", "80", "60", "--out", &ds_s,
        ]),
        "synth",
    );
    let tiny = [
        "--trees",
        "1",
        "--max-depth",
        "4",
        "--fg-pixels",
        "100",
        "--bg-pixels",
        "100",
    ];

    // train: the forest file.
    let forest = p("tiny.forest");
    std::fs::write(&forest, MINE).unwrap();
    let forest_s = s(&forest);
    let mut train = vec!["train", "--data", &ds_s, "--out", &forest_s];
    train.extend(tiny);
    refuses_then_overwrites(&train, &forest, &forest);

    // train --export-samples: the samples file, with the forest not there.
    let samples = p("samples.csv");
    std::fs::write(&samples, MINE).unwrap();
    let other = s(&p("other.forest"));
    let samples_s = s(&samples);
    let mut export_samples = vec!["train", "--data", &ds_s, "--out", &other];
    export_samples.extend(["--export-samples", &samples_s]);
    export_samples.extend(tiny);
    refuses_then_overwrites(&export_samples, &samples, &samples);

    // tune-votes: its output forest (a copy of the trained one that the user keeps).
    let tuned = p("tuned.forest");
    std::fs::write(&tuned, MINE).unwrap();
    let tuned_s = s(&tuned);
    refuses_then_overwrites(
        &[
            "tune-votes",
            "--data",
            &ds_s,
            "--forest",
            &forest_s,
            "--out",
            &tuned_s,
        ],
        &tuned,
        &tuned,
    );

    // eval: a folder that holds the user's files.
    let eval = p("eval");
    std::fs::create_dir(&eval).unwrap();
    std::fs::write(eval.join("report.json"), MINE).unwrap();
    let eval_s = s(&eval);
    refuses_then_overwrites(
        &[
            "eval",
            "--data",
            &ds_s,
            "--forest",
            &forest_s,
            "--out",
            &eval_s,
            "--overlays",
            "0",
        ],
        &eval,
        &eval.join("report.json"),
    );

    // export: the MCAP file.
    let mcap = p("ds.mcap");
    std::fs::write(&mcap, MINE).unwrap();
    let mcap_s = s(&mcap);
    refuses_then_overwrites(&["export", "--data", &ds_s, "--out", &mcap_s], &mcap, &mcap);
}

#[test]
fn the_paper_run_refuses_a_folder_that_is_not_its_own() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("mine");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("notes.txt"), MINE).unwrap();
    let r = armpose(&["paper", "--quick", "--out", out.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        !r.status.success(),
        "paper wrote into a folder of the user's"
    );
    assert!(err.contains("mine") && err.contains("--overwrite"), "{err}");
    assert_eq!(std::fs::read(out.join("notes.txt")).unwrap(), MINE);
    assert_eq!(
        std::fs::read_dir(&out).unwrap().count(),
        1,
        "paper left files in a folder it refused"
    );
}
