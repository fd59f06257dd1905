//! The topics armpose writes a recording with (`armpose export`, `armpose record --format mcap`)
//! and reads first when a recording has several of a type.

/// Depth images, `sensor_msgs/msg/Image` in `16UC1` millimetres.
pub const DEPTH: &str = "/armpose/depth/image";
/// The depth camera, `sensor_msgs/msg/CameraInfo`, one per depth image.
pub const CAMERA_INFO: &str = "/armpose/depth/camera_info";
/// The encoders, `sensor_msgs/msg/JointState`.
pub const ENCODERS: &str = "/joint_states";
/// The corrected pose, `sensor_msgs/msg/JointState`.
pub const CORRECTED: &str = "/armpose/joint_states";
/// Part labels, `sensor_msgs/msg/Image` in `mono8` (class ids: 0 background, k part k).
pub const LABELS: &str = "/armpose/labels";
/// Part labels as colours, `sensor_msgs/msg/Image` in `rgb8`.
pub const LABELS_COLOUR: &str = "/armpose/labels/colour";
/// The joint estimates, `visualization_msgs/msg/MarkerArray` of spheres coloured by confidence.
pub const JOINTS: &str = "/armpose/joints";
/// Transforms, `tf2_msgs/msg/TFMessage`.
pub const TF: &str = "/tf";
/// Transforms valid at every time, `tf2_msgs/msg/TFMessage`.
pub const TF_STATIC: &str = "/tf_static";
/// The robot's URDF, `std_msgs/msg/String`, latched.
pub const ROBOT_DESCRIPTION: &str = "/robot_description";
/// A generated frame's ground truth, `std_msgs/msg/String` holding the dataset's truth record as
/// JSON, stamped as its depth image.
pub const TRUTH: &str = "/armpose/truth";

/// The frame of an external camera in an exported recording (a camera not on the robot).
pub const EXTERNAL_CAMERA_FRAME: &str = "armpose_camera";

/// A dataset's time 0 in an exported recording, nanoseconds since the Unix epoch
/// (2023-11-14 22:13:20 UTC): a fixed instant, so that an export is the same bytes every time.
pub const DATASET_EPOCH_NS: u64 = 1_700_000_000_000_000_000;
