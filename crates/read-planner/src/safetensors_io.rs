//! Whole-file safetensors I/O shared by the retrieval database and training checkpoints:
//! atomic writes, bounded reads that name the file, and the CRC-32 of a file's data.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{Device, Tensor};

use crate::error::{PlannerError, Result};

/// The safetensors bytes of named tensors with optional header metadata (`path` is for
/// messages).
pub fn serialize_safetensors(
    path: &Path,
    tensors: &[(String, Tensor)],
    metadata: Option<HashMap<String, String>>,
) -> Result<Vec<u8>> {
    let err = |reason: String| PlannerError::Safetensors { path: path.to_path_buf(), reason };
    let contiguous = tensors
        .iter()
        .map(|(k, t)| Ok((k.clone(), t.contiguous()?)))
        .collect::<Result<Vec<(String, Tensor)>>>()?;
    safetensors::serialize(contiguous.iter().map(|(k, t)| (k.as_str(), t)), metadata)
        .map_err(|e| err(e.to_string()))
}

/// Writes named tensors (and optional header metadata) to `path` atomically.
pub fn write_safetensors(
    path: &Path,
    tensors: &[(String, Tensor)],
    metadata: Option<HashMap<String, String>>,
) -> Result<()> {
    let bytes = serialize_safetensors(path, tensors, metadata)?;
    read_fs::write_atomic(path, &bytes)?;
    Ok(())
}

/// CRC-32 of a safetensors file's data section (the bytes after the header).
pub fn data_crc32(path: &Path, bytes: &[u8]) -> Result<u32> {
    let (header_len, _) = safetensors::SafeTensors::read_metadata(bytes).map_err(|e| {
        PlannerError::Safetensors { path: path.to_path_buf(), reason: e.to_string() }
    })?;
    let start = 8usize.saturating_add(header_len).min(bytes.len());
    Ok(crc32fast::hash(&bytes[start..]))
}

/// The largest safetensors file read whole (checkpoints, databases): far above any
/// preset's, and small enough that a corrupt length cannot exhaust memory.
pub const MAX_SAFETENSORS_BYTES: u64 = 16 << 30;

/// A safetensors file read whole: its tensors, its header metadata and its bytes.
pub type SafetensorsContents = (HashMap<String, Tensor>, HashMap<String, String>, Vec<u8>);

/// Reads every tensor of a safetensors file and its header metadata.
pub fn read_safetensors(path: &Path) -> Result<SafetensorsContents> {
    let bytes = read_fs::read_bounded(path, MAX_SAFETENSORS_BYTES).map_err(|e| match e {
        read_fs::FsError::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => {
            PlannerError::MissingFile { path: path.to_path_buf() }
        }
        other => other.into(),
    })?;
    let err = |reason: String| PlannerError::Safetensors { path: path.to_path_buf(), reason };
    let (_, header) =
        safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| err(e.to_string()))?;
    let metadata = header.metadata().clone().unwrap_or_default();
    let tensors = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu)?;
    Ok((tensors, metadata, bytes))
}
