//! Tests that open a network participant (DDS) run in a network namespace of their own, made
//! with `unshare -n`: it holds only loopback, so nothing they send (multicast included) can leave
//! the machine ([`in_private_network`]); the Cyclone DDS peer there talks unicast only.

pub use armpose_dds::netns::in_private_network;

/// Cyclone DDS (the Python peer) on loopback, unicast only: no multicast, peers at 127.0.0.1,
/// participant indices within the same-host ports RustDDS probes (0 to 11). For the peer's
/// environment (`CYCLONEDDS_URI`).
pub const CYCLONEDDS_URI: &str = "<CycloneDDS><Domain id=\"any\"><General><Interfaces>\
    <NetworkInterface address=\"127.0.0.1\"/></Interfaces><AllowMulticast>false</AllowMulticast>\
    <MaxMessageSize>65500B</MaxMessageSize></General><Internal><SocketReceiveBufferSize \
    min=\"default\" max=\"4MB\"/></Internal><Discovery><ParticipantIndex>auto</ParticipantIndex>\
    <MaxAutoParticipantIndex>11</MaxAutoParticipantIndex><Peers><Peer address=\"127.0.0.1\"/>\
    </Peers></Discovery></Domain></CycloneDDS>";
