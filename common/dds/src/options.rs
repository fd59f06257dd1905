//! Where the participant joins the graph: the domain and the network interfaces.

use std::net::{IpAddr, Ipv4Addr};

use crate::error::DdsError;

/// The highest ROS 2 domain id (the RTPS port formula leaves no room above it).
pub const MAX_DOMAIN_ID: u16 = 232;

/// Where and how the participant joins the ROS 2 graph.
#[derive(Debug, Clone, PartialEq)]
pub struct DdsOptions {
    /// The DDS domain (ROS 2's `ROS_DOMAIN_ID`).
    pub domain_id: u16,
    /// The interfaces discovery and data use, by address; empty: every interface.
    pub interfaces: Vec<IpAddr>,
}

impl DdsOptions {
    /// Domain from ROS_DOMAIN_ID (else 0), interfaces [127.0.0.1].
    pub fn from_env() -> Result<DdsOptions, DdsError> {
        let value = std::env::var("ROS_DOMAIN_ID").ok();
        Ok(DdsOptions {
            domain_id: domain_id_of(value.as_deref())?,
            interfaces: vec![IpAddr::V4(Ipv4Addr::LOCALHOST)],
        })
    }
}

/// The domain id that `ROS_DOMAIN_ID=value` gives: 0 when unset or empty (as rcl reads it).
pub fn domain_id_of(value: Option<&str>) -> Result<u16, DdsError> {
    let Some(v) = value.map(str::trim).filter(|v| !v.is_empty()) else {
        return Ok(0);
    };
    v.parse::<u16>()
        .ok()
        .filter(|&d| d <= MAX_DOMAIN_ID)
        .ok_or_else(|| DdsError::DomainId {
            value: v.to_string(),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_domain_comes_from_ros_domain_id() {
        assert_eq!(domain_id_of(None).unwrap(), 0);
        assert_eq!(domain_id_of(Some("")).unwrap(), 0);
        assert_eq!(domain_id_of(Some("7")).unwrap(), 7);
        assert_eq!(domain_id_of(Some(" 232 ")).unwrap(), 232);
        for bad in ["233", "-1", "x", "1.5", "70000"] {
            let e = domain_id_of(Some(bad)).unwrap_err();
            assert_eq!(
                e.to_string(),
                format!("ROS_DOMAIN_ID={bad:?} is not a ROS 2 domain id (a number 0..=232)")
            );
        }
    }
}
