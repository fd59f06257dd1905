//! The messages' `.msg` definitions, and the `ros2msg` schema text an MCAP channel carries: the
//! message's own definition, then each type it uses under a `MSG:` line, as rosbag2 writes it.

use crate::msg;

/// A ROS 2 message type that a recording's channel can carry.
pub trait RosMessage: serde::Serialize + serde::de::DeserializeOwned {
    /// The type's full name, `package/msg/Type`.
    const NAME: &'static str;
}

macro_rules! ros_message {
    ($($t:ty => $name:literal),* $(,)?) => {
        $(impl RosMessage for $t {
            const NAME: &'static str = $name;
        })*
    };
}

ros_message! {
    msg::Image => "sensor_msgs/msg/Image",
    msg::CameraInfo => "sensor_msgs/msg/CameraInfo",
    msg::JointState => "sensor_msgs/msg/JointState",
    msg::TfMessage => "tf2_msgs/msg/TFMessage",
    msg::MarkerArray => "visualization_msgs/msg/MarkerArray",
    msg::StringMsg => "std_msgs/msg/String",
}

/// Every definition armpose uses, by `package/Type` (ROS 2 Jazzy's fields, without comments).
const DEFINITIONS: &[(&str, &str)] = &[
    ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n"),
    ("builtin_interfaces/Duration", "int32 sec\nuint32 nanosec\n"),
    (
        "std_msgs/Header",
        "builtin_interfaces/Time stamp\nstring frame_id\n",
    ),
    ("std_msgs/String", "string data\n"),
    (
        "std_msgs/ColorRGBA",
        "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n",
    ),
    (
        "sensor_msgs/Image",
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n\
         uint8 is_bigendian\nuint32 step\nuint8[] data\n",
    ),
    (
        "sensor_msgs/CompressedImage",
        "std_msgs/Header header\nstring format\nuint8[] data\n",
    ),
    (
        "sensor_msgs/RegionOfInterest",
        "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n",
    ),
    (
        "sensor_msgs/CameraInfo",
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\n\
         float64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\n\
         uint32 binning_y\nsensor_msgs/RegionOfInterest roi\n",
    ),
    (
        "sensor_msgs/JointState",
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n\
         float64[] effort\n",
    ),
    ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n"),
    ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n"),
    (
        "geometry_msgs/Quaternion",
        "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n",
    ),
    (
        "geometry_msgs/Pose",
        "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
    ),
    (
        "geometry_msgs/Transform",
        "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
    ),
    (
        "geometry_msgs/TransformStamped",
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n",
    ),
    (
        "tf2_msgs/TFMessage",
        "geometry_msgs/TransformStamped[] transforms\n",
    ),
    ("visualization_msgs/UVCoordinate", "float32 u\nfloat32 v\n"),
    (
        "visualization_msgs/MeshFile",
        "string filename\nuint8[] data\n",
    ),
    (
        "visualization_msgs/Marker",
        "int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\nint32 LINE_STRIP=4\n\
         int32 LINE_LIST=5\nint32 CUBE_LIST=6\nint32 SPHERE_LIST=7\nint32 POINTS=8\n\
         int32 TEXT_VIEW_FACING=9\nint32 MESH_RESOURCE=10\nint32 TRIANGLE_LIST=11\n\
         int32 ARROW_STRIP=12\nint32 ADD=0\nint32 MODIFY=0\nint32 DELETE=2\nint32 DELETEALL=3\n\
         std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\n\
         geometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\n\
         builtin_interfaces/Duration lifetime\nbool frame_locked\ngeometry_msgs/Point[] points\n\
         std_msgs/ColorRGBA[] colors\nstring texture_resource\n\
         sensor_msgs/CompressedImage texture\nvisualization_msgs/UVCoordinate[] uv_coordinates\n\
         string text\nstring mesh_resource\nvisualization_msgs/MeshFile mesh_file\n\
         bool mesh_use_embedded_materials\n",
    ),
    (
        "visualization_msgs/MarkerArray",
        "visualization_msgs/Marker[] markers\n",
    ),
];

/// `package/msg/Type` or `package/Type` as `package/Type`.
fn short_name(name: &str) -> String {
    name.replacen("/msg/", "/", 1)
}

fn definition(name: &str) -> Option<&'static str> {
    let short = short_name(name);
    DEFINITIONS
        .iter()
        .find(|(n, _)| *n == short)
        .map(|(_, d)| *d)
}

/// The message types a definition's fields use (`package/Type`, arrays stripped), in order.
fn field_types(def: &str) -> Vec<String> {
    def.lines()
        .filter(|l| !l.contains('='))
        .filter_map(|l| l.split_whitespace().next())
        .filter(|t| t.contains('/'))
        .map(|t| t.split('[').next().unwrap_or(t).to_string())
        .collect()
}

/// The `ros2msg` schema text of message type `name` (`package/msg/Type`); `None` for a type this
/// crate does not define.
pub fn schema_text(name: &str) -> Option<String> {
    let mut text = definition(name)?.to_string();
    let mut seen = vec![short_name(name)];
    let mut queue = field_types(&text);
    while let Some(t) = (!queue.is_empty()).then(|| queue.remove(0)) {
        if seen.contains(&t) {
            continue;
        }
        let def = definition(&t)?;
        text.push_str(&"=".repeat(80));
        text.push_str(&format!("\nMSG: {t}\n{def}"));
        queue.extend(field_types(def));
        seen.push(t);
    }
    Some(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_schema_holds_every_type_it_uses_once() {
        for name in [
            "sensor_msgs/msg/Image",
            "sensor_msgs/msg/CameraInfo",
            "sensor_msgs/msg/JointState",
            "tf2_msgs/msg/TFMessage",
            "visualization_msgs/msg/MarkerArray",
            "std_msgs/msg/String",
        ] {
            let text = schema_text(name).unwrap_or_else(|| panic!("{name} has a definition"));
            for t in field_types(&text) {
                if short_name(name) != t {
                    assert_eq!(
                        text.matches(&format!("MSG: {t}\n")).count(),
                        1,
                        "{name}: {t}"
                    );
                }
            }
        }
        let marker = schema_text("visualization_msgs/msg/MarkerArray").unwrap();
        assert!(marker.starts_with("visualization_msgs/Marker[] markers\n===="));
        assert!(marker.contains("MSG: builtin_interfaces/Time\nint32 sec\n"));
        assert!(schema_text("sensor_msgs/msg/PointCloud2").is_none());
    }
}
