//! The robot model as the fit sees it, set up once per robot: per-link distance grids and
//! bounding spheres, the joints that move each link relative to the camera, the surface samples
//! of the free-space term, and the buffers every frame reuses.

use std::sync::Arc;

use armpose_robot::{Forward, JointConfig, JointId, JointKind, LinkId, Robot};
use nalgebra::{DMatrix, DVector, Matrix3, Point3, Vector3};

use super::{CAMERA_PARAMETERS, DenseParams};
use crate::error::FitError;
use crate::sdf::{SdfGrid, robot_grids};

/// One joint's share in the velocity of a link's points relative to the camera.
#[derive(Debug, Clone, Copy)]
pub(super) struct ChainTerm {
    pub(super) joint: JointId,
    /// Index into the unknowns.
    pub(super) unknown: usize,
    /// +1 (moves the link), -1 (moves the camera), times a mimic's multiplier.
    pub(super) coef: f64,
    pub(super) rotational: bool,
}

/// A point sampled on a link's surface, in the link frame.
#[derive(Debug, Clone, Copy)]
pub(super) struct SurfaceSample {
    pub(super) link: LinkId,
    pub(super) point: Point3<f64>,
    pub(super) normal: Vector3<f64>,
}

/// The dense fit of one robot, built once (its distance grids take a moment) and reused for
/// every frame without allocating.
#[derive(Debug, Clone)]
pub struct DenseFit {
    pub(super) robot_name: String,
    pub(super) n_actuated: usize,
    pub(super) params: DenseParams,
    pub(super) grids: Arc<Vec<Option<SdfGrid>>>,
    /// Links with a grid.
    pub(super) grid_links: Vec<LinkId>,
    /// Per link, the joints that move it relative to the camera.
    pub(super) chains: Vec<Vec<ChainTerm>>,
    /// Per link, the unknowns in its chain (sorted, unique).
    pub(super) touched: Vec<Vec<usize>>,
    /// The adjusted joints, as indices into `Robot::actuated`; the camera's unknowns (for a robot
    /// that carries none) follow them in the solver's vectors.
    pub(super) unknowns: Vec<usize>,
    /// [`CAMERA_PARAMETERS`] for a robot that carries no camera, else 0.
    pub(super) n_camera: usize,
    /// Per link, whether no joint moves it (its pixels place an external camera).
    pub(super) static_links: Vec<bool>,
    pub(super) limits: Vec<Option<(f64, f64)>>,
    pub(super) samples: Vec<SurfaceSample>,
    /// Per link, its label-image value.
    pub(super) link_labels: Vec<u8>,
    /// Per link, its grid's bounding sphere in the link frame: centre and squared radius.
    pub(super) spheres: Vec<(Point3<f64>, f64)>,
    pub(super) camera_link: Option<LinkId>,
    pub(super) buf: Buffers,
}

#[derive(Debug, Clone)]
pub(super) struct Buffers {
    pub(super) fwd: Forward,
    /// Per link, the inverse of its pose as a rotation matrix and a translation.
    pub(super) link_inv: Vec<(Matrix3<f64>, Vector3<f64>)>,
    /// Per link with a grid, the centre of its grid's bounding sphere in the root frame.
    pub(super) sphere_centre: Vec<Vector3<f64>>,
    /// Per joint, its motion axis and axis point in the root frame.
    pub(super) axes: Vec<(Vector3<f64>, Vector3<f64>)>,
    /// The current camera pose: the transpose of its rotation, and its position (root frame).
    pub(super) cam_rt: Matrix3<f64>,
    pub(super) cam_t: Vector3<f64>,
    /// Whether the camera's unknowns are adjusted in this fit.
    pub(super) free_camera: bool,
    /// Observed points, camera frame, with their labels.
    pub(super) points: Vec<(Vector3<f64>, u8)>,
    /// Per point, the link it was last associated with (`None`: not the robot's).
    pub(super) assoc: Vec<Option<LinkId>>,
    /// Distance (in grid pixels) of each label-grid pixel to the nearest robot pixel.
    pub(super) dt: Vec<f32>,
    pub(super) hess: DMatrix<f64>,
    pub(super) hess_data: DMatrix<f64>,
    pub(super) grad: DVector<f64>,
    pub(super) system: DMatrix<f64>,
    pub(super) step: DVector<f64>,
    pub(super) row: DVector<f64>,
    pub(super) theta: JointConfig,
    pub(super) trial: JointConfig,
    pub(super) unit: DVector<f64>,
    /// The current configuration's curvature and gradient, kept while a step is tried.
    pub(super) saved_hess: DMatrix<f64>,
    pub(super) saved_hess_data: DMatrix<f64>,
    pub(super) saved_grad: DVector<f64>,
}

impl DenseFit {
    /// A dense fit for `robot`: builds every link's distance grid and surface samples.
    pub fn new(robot: &Robot, params: DenseParams) -> Result<DenseFit, FitError> {
        params.check()?;
        let grids = robot_grids(robot, &params.grid)?;
        let grid_links: Vec<LinkId> = (0..robot.links.len())
            .filter(|&l| grids[l].is_some())
            .collect();
        let camera_chain: &[JointId] = robot
            .camera_link
            .map_or(&[][..], |c| robot.ancestors[c].as_slice());
        // The actuated joint (and factor) that drives joint k.
        let driver = |k: JointId| -> Option<(usize, f64)> {
            let joint = &robot.joints[k];
            if joint.kind == JointKind::Fixed {
                return None;
            }
            match (robot.actuated_index[k], joint.mimic) {
                (Some(i), _) => Some((i, 1.0)),
                (None, Some(m)) => robot.actuated_index[m.target].map(|i| (i, m.multiplier)),
                (None, None) => None,
            }
        };
        let mut unknowns: Vec<usize> = Vec::new();
        let raw: Vec<Vec<(JointId, usize, f64)>> = (0..robot.links.len())
            .map(|l| {
                let own = &robot.ancestors[l];
                let mut terms = Vec::new();
                for &k in own.iter().filter(|k| !camera_chain.contains(k)) {
                    if let Some((i, f)) = driver(k) {
                        terms.push((k, i, f));
                    }
                }
                for &k in camera_chain.iter().filter(|k| !own.contains(k)) {
                    if let Some((i, f)) = driver(k) {
                        terms.push((k, i, -f));
                    }
                }
                terms
            })
            .collect();
        for terms in &raw {
            for &(_, i, _) in terms {
                if !unknowns.contains(&i) {
                    unknowns.push(i);
                }
            }
        }
        unknowns.sort_unstable();
        let chains: Vec<Vec<ChainTerm>> = raw
            .iter()
            .map(|terms| {
                terms
                    .iter()
                    .map(|&(k, i, coef)| ChainTerm {
                        joint: k,
                        unknown: unknowns.binary_search(&i).expect("collected above"),
                        coef,
                        rotational: robot.joints[k].kind.is_rotational(),
                    })
                    .collect()
            })
            .collect();
        let n_camera = if robot.camera_link.is_none() {
            CAMERA_PARAMETERS
        } else {
            0
        };
        let n_joints = unknowns.len();
        let touched = chains
            .iter()
            .map(|c| {
                let mut t: Vec<usize> = c.iter().map(|t| t.unknown).collect();
                t.sort_unstable();
                t.dedup();
                t.extend(n_joints..n_joints + n_camera);
                t
            })
            .collect();
        let limits = unknowns.iter().map(|&i| robot.bounded_limits(i)).collect();
        // Surface samples: each link's share of the budget by its surface area (cells).
        let total_cells: usize = grid_links
            .iter()
            .filter_map(|&l| grids[l].as_ref())
            .map(SdfGrid::surface_cells)
            .sum();
        let mut samples = Vec::new();
        for &l in &grid_links {
            let g = grids[l].as_ref().expect("grid link");
            let cells = g.surface_cells();
            if cells == 0 || params.surface_samples == 0 {
                continue;
            }
            let share = (params.surface_samples as f64 * cells as f64 / total_cells as f64)
                .ceil()
                .max(1.0);
            let every = (cells as f64 / share).ceil() as usize;
            samples.extend(
                g.surface_points(every)
                    .into_iter()
                    .map(|(p, n)| SurfaceSample {
                        link: l,
                        point: Point3::from(p),
                        normal: n,
                    }),
            );
        }
        let spheres = grids
            .iter()
            .map(|g| {
                g.as_ref().map_or((Point3::origin(), 0.0), |g| {
                    let (lo, hi) = g.bounds();
                    (
                        Point3::from((lo + hi) * 0.5),
                        (hi - lo).norm_squared() * 0.25,
                    )
                })
            })
            .collect();
        let n = unknowns.len() + n_camera;
        let n_act = robot.actuated.len();
        let static_links = (0..robot.links.len())
            .map(|l| robot.ancestors[l].iter().all(|&k| driver(k).is_none()))
            .collect();
        Ok(DenseFit {
            robot_name: robot.name.clone(),
            n_actuated: n_act,
            buf: Buffers {
                fwd: Forward::for_robot(robot),
                link_inv: vec![(Matrix3::identity(), Vector3::zeros()); robot.links.len()],
                sphere_centre: vec![Vector3::zeros(); robot.links.len()],
                axes: vec![(Vector3::zeros(), Vector3::zeros()); robot.joints.len()],
                cam_rt: Matrix3::identity(),
                cam_t: Vector3::zeros(),
                free_camera: false,
                points: Vec::with_capacity(params.max_points),
                assoc: Vec::with_capacity(params.max_points),
                dt: Vec::new(),
                hess: DMatrix::zeros(n, n),
                hess_data: DMatrix::zeros(n, n),
                grad: DVector::zeros(n),
                system: DMatrix::zeros(n, n),
                step: DVector::zeros(n),
                row: DVector::zeros(n),
                theta: JointConfig(vec![0.0; n_act]),
                trial: JointConfig(vec![0.0; n_act]),
                unit: DVector::zeros(n),
                saved_hess: DMatrix::zeros(n, n),
                saved_hess_data: DMatrix::zeros(n, n),
                saved_grad: DVector::zeros(n),
            },
            params,
            grids,
            grid_links,
            chains,
            touched,
            unknowns,
            n_camera,
            static_links,
            limits,
            samples,
            link_labels: (0..robot.links.len())
                .map(|l| robot.parts.link_label(l))
                .collect(),
            spheres,
            camera_link: robot.camera_link,
        })
    }

    /// The settings.
    pub fn params(&self) -> &DenseParams {
        &self.params
    }

    /// The joints the fit adjusts, as indices into `Robot::actuated`.
    pub fn unknowns(&self) -> &[usize] {
        &self.unknowns
    }

    /// Surface samples of the free-space term, over all links.
    pub fn surface_samples(&self) -> usize {
        self.samples.len()
    }

    /// Cells in all distance grids.
    pub fn grid_cells(&self) -> usize {
        self.grids.iter().flatten().map(SdfGrid::cells).sum()
    }

    /// Bytes of all distance grids.
    pub fn grid_bytes(&self) -> usize {
        self.grids.iter().flatten().map(SdfGrid::bytes).sum()
    }
}
