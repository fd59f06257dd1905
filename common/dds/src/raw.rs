//! Samples as raw CDR: rustdds writes and strips the 4-byte encapsulation header itself, so these
//! adapters give it the body of what [`armpose_ros2::cdr::encode`] made and give back the header
//! and body that [`armpose_ros2::cdr::decode`] reads (the same bytes as an MCAP message).

use ros2_client::dds::rustdds::{
    RepresentationIdentifier,
    bytes::Bytes,
    no_key::{Decode, DefaultDecoder, DeserializerAdapter, SerializerAdapter},
};

/// A message's CDR bytes, encapsulation header first.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct RawCdr(pub Vec<u8>);

/// Why bytes are no CDR sample.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub(crate) struct RawCdrError(String);

/// The rustdds adapter of [`RawCdr`] samples.
pub(crate) struct RawCdrAdapter;

impl SerializerAdapter<RawCdr> for RawCdrAdapter {
    type Error = RawCdrError;

    fn output_encoding() -> RepresentationIdentifier {
        RepresentationIdentifier::CDR_LE
    }

    fn to_bytes(v: &RawCdr) -> Result<Bytes, RawCdrError> {
        match v.0.get(..4) {
            Some(head) if head == armpose_ros2::cdr::CDR_LE => {
                Ok(Bytes::copy_from_slice(&v.0[4..]))
            }
            Some(head) => Err(RawCdrError(format!(
                "encapsulation header {head:02x?}, expected {:02x?} (little-endian plain CDR)",
                armpose_ros2::cdr::CDR_LE
            ))),
            None => Err(RawCdrError(format!(
                "{} bytes are no CDR message (its header alone is 4)",
                v.0.len()
            ))),
        }
    }
}

impl DeserializerAdapter<RawCdr> for RawCdrAdapter {
    type Error = RawCdrError;
    type Decoded = RawCdr;

    fn supported_encodings() -> &'static [RepresentationIdentifier] {
        &[
            RepresentationIdentifier::CDR_LE,
            RepresentationIdentifier::CDR_BE,
        ]
    }

    fn transform_decoded(d: RawCdr) -> RawCdr {
        d
    }
}

/// Puts the encapsulation header back in front of a received body.
#[derive(Clone)]
pub(crate) struct RawCdrDecoder;

impl<'de> Decode<'de, RawCdr> for RawCdrDecoder {
    type Error = RawCdrError;

    fn decode_bytes(
        self,
        input: &'de [u8],
        encoding: RepresentationIdentifier,
    ) -> Result<RawCdr, RawCdrError> {
        let mut v = Vec::with_capacity(input.len() + 4);
        v.extend_from_slice(&encoding.to_bytes());
        v.extend_from_slice(&[0, 0]);
        v.extend_from_slice(input);
        Ok(RawCdr(v))
    }
}

impl DefaultDecoder<RawCdr> for RawCdrAdapter {
    type Decoder = RawCdrDecoder;
    const DECODER: RawCdrDecoder = RawCdrDecoder;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sample_goes_out_without_its_header_and_comes_back_with_it() {
        let msg = RawCdr(vec![0, 1, 0, 0, 9, 8, 7]);
        let body = RawCdrAdapter::to_bytes(&msg).unwrap();
        assert_eq!(&body[..], &[9, 8, 7]);
        let back = RawCdrDecoder
            .decode_bytes(&body, RawCdrAdapter::output_encoding())
            .unwrap();
        assert_eq!(back, msg);
        let be = RawCdrDecoder
            .decode_bytes(&body, RepresentationIdentifier::CDR_BE)
            .unwrap();
        assert_eq!(be.0[..4], [0, 0, 0, 0]);
    }

    #[test]
    fn what_is_no_little_endian_cdr_is_refused() {
        let e = RawCdrAdapter::to_bytes(&RawCdr(vec![0, 1])).unwrap_err();
        assert_eq!(
            e.to_string(),
            "2 bytes are no CDR message (its header alone is 4)"
        );
        let e = RawCdrAdapter::to_bytes(&RawCdr(vec![0, 7, 0, 0, 1])).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("encapsulation header [00, 07, 00, 00]"),
            "{e}"
        );
    }
}
