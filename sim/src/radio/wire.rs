//! Radio links as the wire's `LinkQuality` DTO (published on the mesh, shown by the console).

use meshslam_wire::{LinkQuality, NodeId};

use super::Link;

/// The DTO for the link between `a` and `b`; a down link reports loss 1 and rate 0.
pub fn to_link_quality(a: NodeId, b: NodeId, link: &Link) -> LinkQuality {
    // The DTO is f32; values are clamped into the ranges its validation accepts.
    LinkQuality {
        a,
        b,
        rssi_dbm: link.rssi_dbm as f32,
        loss: link.loss.clamp(0.0, 1.0) as f32,
        latency_ms: link.latency_ms.max(0.0) as f32,
        rate_kbps: link.rate_kbps.max(0.0) as f32,
        up: link.up,
    }
}
