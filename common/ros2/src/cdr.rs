//! CDR as ROS 2 puts it on the wire: a four-byte encapsulation header (`00 01`: little-endian plain
//! CDR, `00 00`: big-endian), then the message aligned from the header's end.

use byteorder::{BigEndian, LittleEndian};

use crate::error::Ros2Error;
use crate::schema::RosMessage;

/// The encapsulation header of little-endian plain CDR, as ROS 2 writes it.
pub const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// A message as CDR bytes, encapsulation header first.
pub fn encode<M: RosMessage>(msg: &M) -> Result<Vec<u8>, Ros2Error> {
    let body = cdr_encoding::to_vec::<M, LittleEndian>(msg).map_err(|e| Ros2Error::Encode {
        type_name: M::NAME.to_string(),
        what: e.to_string(),
    })?;
    let mut out = Vec::with_capacity(body.len() + 4);
    out.extend_from_slice(&CDR_LE);
    out.extend_from_slice(&body);
    Ok(out)
}

/// A message from CDR bytes of either byte order; `topic` names it in errors.
pub fn decode<M: RosMessage>(bytes: &[u8], topic: &str) -> Result<M, Ros2Error> {
    decode_as(bytes, topic, M::NAME)
}

/// The first fields of a message of type `type_name` (or all of them) from CDR bytes: `M` is a
/// prefix of the type's fields, e.g. an image's header and size without its pixels.
pub fn decode_as<M: serde::de::DeserializeOwned>(
    bytes: &[u8],
    topic: &str,
    type_name: &str,
) -> Result<M, Ros2Error> {
    let err = |what: String| Ros2Error::Decode {
        topic: topic.to_string(),
        what,
    };
    let (head, body) = bytes.split_at_checked(4).ok_or_else(|| {
        err(format!(
            "a message of {} bytes has no CDR header",
            bytes.len()
        ))
    })?;
    let decoded = match [head[0], head[1]] {
        [0x00, 0x01] => cdr_encoding::from_bytes::<M, LittleEndian>(body),
        [0x00, 0x00] => cdr_encoding::from_bytes::<M, BigEndian>(body),
        other => {
            return Err(err(format!(
                "CDR representation {other:02x?} is not plain CDR (XCDR2 and parameter lists \
                 are not read)"
            )));
        }
    };
    decoded
        .map(|(m, _)| m)
        .map_err(|e| err(format!("not a {type_name} message: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{Header, JointState, Time};

    #[test]
    fn a_joint_state_has_the_bytes_ros_2_gives_it() {
        let js = JointState {
            header: Header {
                stamp: Time { sec: 1, nanosec: 2 },
                frame_id: "b".into(),
            },
            name: vec!["j".into()],
            position: vec![0.5],
            velocity: vec![],
            effort: vec![],
        };
        let bytes = encode(&js).unwrap();
        // Written out by hand from the CDR rules: alignment counts from the header's end.
        let mut want = CDR_LE.to_vec();
        want.extend_from_slice(&1i32.to_le_bytes());
        want.extend_from_slice(&2u32.to_le_bytes());
        want.extend_from_slice(&2u32.to_le_bytes()); // "b\0"
        want.extend_from_slice(b"b\0\0\0"); // + padding to 4
        want.extend_from_slice(&1u32.to_le_bytes()); // one name
        want.extend_from_slice(&2u32.to_le_bytes());
        want.extend_from_slice(b"j\0\0\0");
        want.extend_from_slice(&1u32.to_le_bytes()); // one position, then align 8
        want.extend_from_slice(&0.5f64.to_le_bytes());
        want.extend_from_slice(&0u32.to_le_bytes());
        want.extend_from_slice(&0u32.to_le_bytes());
        assert_eq!(bytes, want);
        assert_eq!(decode::<JointState>(&bytes, "/js").unwrap(), js);
        let e = decode::<JointState>(&bytes[..10], "/js").unwrap_err();
        assert!(
            e.to_string()
                .starts_with("/js: not a sensor_msgs/msg/JointState")
        );
        let mut xcdr2 = bytes.clone();
        xcdr2[1] = 0x07;
        assert!(decode::<JointState>(&xcdr2, "/js").is_err());
    }
}
