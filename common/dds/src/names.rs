//! ROS 2 names and DDS names, both ways: topic `/a/b` is DDS topic `rt/a/b`, message type
//! `pkg/msg/T` is DDS type `pkg::msg::dds_::T_` (the rmw convention every ROS 2 DDS layer uses).

use crate::error::DdsError;

/// The DDS prefix of ROS 2 topics (services and actions use `rq/`, `rr/`).
const TOPIC_PREFIX: &str = "rt";

/// The DDS topic of ROS 2 topic `topic` (`/a/b` -> `rt/a/b`).
pub fn dds_topic(topic: &str) -> Result<String, DdsError> {
    let bad = |reason: &str| DdsError::TopicName {
        topic: topic.to_string(),
        reason: reason.to_string(),
    };
    let rest = topic
        .strip_prefix('/')
        .ok_or_else(|| bad("it must start with /"))?;
    if rest.is_empty() {
        return Err(bad("it has no name after /"));
    }
    for token in rest.split('/') {
        let valid = token
            .chars()
            .next()
            .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
            && token.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
            && !token.contains("__");
        if !valid {
            return Err(bad(
                "each part between / is letters, digits and single _, not starting with a digit",
            ));
        }
    }
    Ok(format!("{TOPIC_PREFIX}/{rest}"))
}

/// The ROS 2 topic of DDS topic `dds` (`rt/a/b` -> `/a/b`); `None` for a DDS topic that is no
/// ROS 2 topic (a service's, an action's, or DDS's own).
pub fn ros_topic(dds: &str) -> Option<String> {
    let rest = dds.strip_prefix(TOPIC_PREFIX)?.strip_prefix('/')?;
    (!rest.is_empty()).then(|| format!("/{rest}"))
}

/// The package, interface kind (`msg`) and name of a ROS 2 type name `pkg/msg/T`.
fn split_ros_type(ros_type: &str) -> Option<(&str, &str, &str)> {
    let mut parts = ros_type.split('/');
    let (pkg, kind, name) = (parts.next()?, parts.next()?, parts.next()?);
    let ident = |s: &str| !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
    (parts.next().is_none() && ident(pkg) && ident(kind) && ident(name))
        .then_some((pkg, kind, name))
}

/// The DDS type of ROS 2 type `ros_type` (`sensor_msgs/msg/Image` ->
/// `sensor_msgs::msg::dds_::Image_`).
pub fn dds_type(ros_type: &str) -> Result<String, DdsError> {
    let (pkg, kind, name) = split_ros_type(ros_type).ok_or_else(|| DdsError::TypeName {
        type_name: ros_type.to_string(),
    })?;
    Ok(format!("{pkg}::{kind}::dds_::{name}_"))
}

/// The ROS 2 type of DDS type `dds` (`sensor_msgs::msg::dds_::Image_` ->
/// `sensor_msgs/msg/Image`); `None` for a DDS type not named the ROS 2 way.
pub fn ros_type(dds: &str) -> Option<String> {
    let mut parts = dds.split("::");
    let (pkg, kind, dds_, name) = (parts.next()?, parts.next()?, parts.next()?, parts.next()?);
    let name = name.strip_suffix('_')?;
    let ros = format!("{pkg}/{kind}/{name}");
    (parts.next().is_none() && dds_ == "dds_" && split_ros_type(&ros).is_some()).then_some(ros)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ros2_client::{MessageTypeName, Name, NodeName};

    #[test]
    fn topics_map_both_ways() {
        for (ros, dds) in [
            ("/camera/depth/image_raw", "rt/camera/depth/image_raw"),
            ("/tf", "rt/tf"),
            ("/armpose/joint_states", "rt/armpose/joint_states"),
        ] {
            assert_eq!(dds_topic(ros).unwrap(), dds);
            assert_eq!(ros_topic(dds).as_deref(), Some(ros));
            // the same as ros2-client names them
            let node = NodeName::new("/", "n").unwrap();
            assert_eq!(Name::parse(ros).unwrap().to_dds_name("rt", &node, ""), dds);
        }
    }

    #[test]
    fn what_is_no_ros_topic_is_refused_or_left_out() {
        for bad in ["tf", "/", "/a//b", "/a/", "/1a", "/a-b", "/a__b", ""] {
            let e = dds_topic(bad).unwrap_err();
            assert!(e.to_string().starts_with(&format!("{bad:?} is not")), "{e}");
        }
        // DDS's own topic, a service's request topic, and names that only look alike
        for other in [
            "ros_discovery_info",
            "rq/add_two_intsRequest",
            "rt",
            "rt/",
            "rtx/a",
        ] {
            assert_eq!(ros_topic(other), None, "{other}");
        }
    }

    #[test]
    fn types_map_both_ways() {
        for (ros, dds) in [
            ("sensor_msgs/msg/Image", "sensor_msgs::msg::dds_::Image_"),
            ("tf2_msgs/msg/TFMessage", "tf2_msgs::msg::dds_::TFMessage_"),
            ("std_msgs/msg/String", "std_msgs::msg::dds_::String_"),
        ] {
            assert_eq!(dds_type(ros).unwrap(), dds);
            assert_eq!(ros_type(dds).as_deref(), Some(ros));
            let (pkg, _, name) = split_ros_type(ros).unwrap();
            assert_eq!(MessageTypeName::new(pkg, name).dds_msg_type(), dds);
        }
        for bad in [
            "Image",
            "sensor_msgs/Image",
            "a/msg/B/c",
            "a//B",
            "a/msg/B-c",
        ] {
            assert!(dds_type(bad).is_err(), "{bad}");
        }
        for other in [
            "rmw_dds_common::msg::dds_::ParticipantEntitiesInfo",
            "sensor_msgs::msg::Image_",
            "DCPSParticipant",
            "a::msg::dds_::B_::C",
        ] {
            assert_eq!(ros_type(other), None, "{other}");
        }
    }
}
