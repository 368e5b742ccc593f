//! `hugdrl policy info`: a weight blob validated as the ECU validates it,
//! and what it holds.

use firmware_core::policy::format::Layer;
use firmware_core::policy::{BlobError, Policy};

/// Scratch the validation allows (the paper CNN needs the most).
const INFO_SCRATCH: usize = 18_000;

/// A validated blob's header, provenance and layers.
#[derive(Clone, Debug, PartialEq)]
pub struct BlobInfo {
    /// Bytes.
    pub len: usize,
    /// Format version.
    pub format_version: u16,
    /// CRC-32 of the blob.
    pub crc: u32,
    /// Model kind and input, as `Debug` text.
    pub model: String,
    /// Input layout id.
    pub layout_id: u8,
    /// Multiply-accumulates per decision.
    pub macs: u64,
    /// Training algorithm, seed, steps and weights id.
    pub provenance: (String, u64, u64, u32),
    /// One line per layer.
    pub layers: Vec<String>,
}

/// Validates `bytes` as the ECU does and describes them.
///
/// # Errors
/// The blob does not validate.
pub fn blob_info(bytes: &[u8]) -> Result<BlobInfo, BlobError> {
    let p = Policy::<INFO_SCRATCH>::from_bytes(bytes)?;
    let m = p.model();
    let pr = p.provenance();
    let layers = m
        .layers
        .iter()
        .map(|l| match l {
            Layer::Dense { in_features, out_features, relu, output, .. } => format!(
                "Dense {in_features} → {out_features}{} (out scale {:.5}, zp {})",
                if *relu { " + ReLU" } else { "" },
                output.scale,
                output.zero_point
            ),
            Layer::Conv2d { out_channels, kernel, relu, output, .. } => format!(
                "Conv2d {out_channels}@{kernel}×{kernel}{} (out scale {:.5}, zp {})",
                if *relu { " + ReLU" } else { "" },
                output.scale,
                output.zero_point
            ),
            Layer::MaxPool2d { size } => format!("MaxPool2d {size}"),
            Layer::Flatten => "Flatten".to_string(),
            Layer::Lut { function, .. } => format!("Lut {function:?}"),
            Layer::Head { weights, scale, .. } => {
                format!("Head {} → 1, tanh in f32 (sum scale {scale:.3e})", weights.len())
            }
        })
        .collect();
    Ok(BlobInfo {
        len: bytes.len(),
        format_version: m.format_version,
        crc: p.blob_crc(),
        model: format!("model {:?}, input {:?}", m.kind, m.input.shape),
        layout_id: m.input.layout_id,
        macs: p.macs(),
        provenance: (pr.algorithm.to_string(), pr.seed, pr.steps, pr.weights_id),
        layers,
    })
}

impl std::fmt::Display for BlobInfo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "valid hugdrl weight blob, format {}, {} bytes, CRC-32 {:08x}",
            self.format_version, self.len, self.crc
        )?;
        writeln!(f, "{} (layout {}), {} MACs per decision", self.model, self.layout_id, self.macs)?;
        let (algorithm, seed, steps, id) = &self.provenance;
        write!(f, "trained by {algorithm} (seed {seed}, {steps} steps), weights id {id}")?;
        for (k, l) in self.layers.iter().enumerate() {
            write!(f, "\n  layer {k}: {l}")?;
        }
        Ok(())
    }
}
