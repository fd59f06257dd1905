//! The `--robot` argument: a path, the project's default robot, or the robot a dataset names.

use std::path::PathBuf;

use anyhow::{Context, bail};
use armpose_dataset::Manifest;
use armpose_forest::ClassTable;
use armpose_robot::Robot;

/// Loads the robot named on the command line, or the embedded default robot.
pub fn load(path: Option<&PathBuf>) -> anyhow::Result<Robot> {
    match path {
        Some(p) => Robot::load(p).with_context(|| format!("loading robot from {}", p.display())),
        None => armpose_models::default_robot().context("loading the default robot"),
    }
}

/// The URDF text of a robot: its file, or the embedded default robot's.
pub fn urdf_text(robot: &Robot) -> anyhow::Result<String> {
    match std::fs::read_to_string(&robot.urdf_path) {
        Ok(t) => Ok(t),
        Err(_) if robot.urdf_path.ends_with("dual_wam.urdf") => {
            Ok(armpose_models::DEFAULT_ROBOT_URDF.to_string())
        }
        Err(e) => Err(e).with_context(|| format!("reading {}", robot.urdf_path.display())),
    }
}

/// The robot of a dataset: `--robot` if given, else the default robot if the dataset shows it,
/// else the URDF the manifest names. The robot must match the manifest's name and table hash.
pub fn for_dataset(
    path: Option<&PathBuf>,
    manifest: &Manifest,
    dataset: &std::path::Path,
) -> anyhow::Result<Robot> {
    let robot = match path {
        Some(_) => load(path)?,
        None => {
            let default = load(None)?;
            if default.name == manifest.robot.name && default.table_hash() == manifest.robot.hash {
                default
            } else if let Some(src) = &manifest.robot.source {
                Robot::load(src).with_context(|| {
                    format!(
                        "loading the robot that {} names ({src}); pass --robot",
                        dataset.display()
                    )
                })?
            } else {
                bail!(
                    "{} shows robot '{}', which is not the default robot: pass --robot",
                    dataset.display(),
                    manifest.robot.name
                );
            }
        }
    };
    if robot.name != manifest.robot.name || robot.table_hash() != manifest.robot.hash {
        bail!(
            "{}: dataset of robot '{}' (table hash {:.12}…), but the robot given is '{}' ({:.12}…)",
            dataset.display(),
            manifest.robot.name,
            manifest.robot.hash,
            robot.name,
            robot.table_hash()
        );
    }
    Ok(robot)
}

/// The forest's class table for a robot: background, then its parts; its estimated joints; and per
/// class the joints it votes for.
pub fn class_table(robot: &Robot) -> ClassTable {
    let est = &robot.parts.estimated;
    let mut class_names = vec!["background".to_string()];
    let mut votes_for = vec![Vec::new()];
    for p in &robot.parts.parts {
        class_names.push(p.name.clone());
        votes_for.push(
            p.votes_for
                .iter()
                .filter_map(|j| est.iter().position(|e| e == j))
                .map(|i| i as u16)
                .collect(),
        );
    }
    ClassTable {
        class_names,
        joint_names: est.iter().map(|&j| robot.joints[j].name.clone()).collect(),
        votes_for,
    }
}

/// The forest named on the command line, or the shipped forest when none is given; either must
/// have been trained for `robot`. Returns the forest and a name for messages.
pub fn forest_for(
    path: Option<&PathBuf>,
    robot: &Robot,
) -> anyhow::Result<(armpose_forest::Forest, String)> {
    Ok(armpose_models::forest_for(
        path.map(|p| p.as_path()),
        robot,
    )?)
}

/// A dataset with ground truth, its robot and a forest of that robot: what `eval` and
/// `tune-votes` score.
pub struct Scoring {
    pub dataset: armpose_dataset::Dataset,
    pub manifest: Manifest,
    pub robot: Robot,
    pub forest: armpose_forest::Forest,
    /// The forest's file, or "the shipped forest".
    pub forest_name: String,
}

/// What to score: the dataset, the forest and the robot (options shared by `eval` and
/// `tune-votes`).
#[derive(clap::Args)]
pub struct ScoringArgs {
    /// The dataset to score on, with ground truth (a held-out test set for `eval`, a validation
    /// set made with another seed for `tune-votes`).
    #[arg(long)]
    pub data: PathBuf,
    /// The forest file (default: the shipped forest of the default robot).
    #[arg(long)]
    pub forest: Option<PathBuf>,
    /// The robot (default: the one the dataset shows).
    #[arg(long)]
    pub robot: Option<PathBuf>,
}

/// Opens a dataset to score a forest on; `labels`: the scoring needs label images too. `what`
/// names the use in errors.
pub fn open_scoring(args: &ScoringArgs, labels: bool, what: &str) -> anyhow::Result<Scoring> {
    let (data, robot, forest) = (&args.data, args.robot.as_ref(), args.forest.as_ref());
    let dataset = armpose_dataset::Dataset::open(data)
        .with_context(|| format!("opening {}", data.display()))?;
    let manifest = dataset.manifest().clone();
    if !manifest.has_truth || (labels && !manifest.has_labels) {
        let needs = if labels {
            "labels and ground truth"
        } else {
            "ground truth"
        };
        bail!("{}: {what} needs {needs}", data.display());
    }
    let robot = for_dataset(robot, &manifest, data)?;
    let (forest, forest_name) = forest_for(forest, &robot)?;
    if forest.header.classes != class_table(&robot) {
        bail!("{forest_name}: the forest's class table differs from the robot's");
    }
    if let Some(trained) = &forest.header.camera
        && !trained.same_camera(&manifest.camera)
    {
        bail!(
            "{}: taken with the camera {}, but {forest_name} was trained for {trained}",
            data.display(),
            manifest.camera
        );
    }
    Ok(Scoring {
        dataset,
        manifest,
        robot,
        forest,
        forest_name,
    })
}
