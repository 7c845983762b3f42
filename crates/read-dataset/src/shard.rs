//! One safetensors shard: writing it from buffered episodes, and reading it in place
//! through a memory map.

use std::collections::HashMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::ops::Range;
use std::path::{Path, PathBuf};

use memmap2::Mmap;
use ndarray::{ArrayView3, ArrayView4};
use read_motion::POSE_DIM;
use safetensors::tensor::{Dtype, Metadata, TensorInfo};
use safetensors::{SafeTensorError, SafeTensors};

use crate::{DatasetError, ImageSize, Result};

/// Name of the `[N, H, W, 3]` `u8` colour tensor.
pub const RGB: &str = "rgb";
/// Name of the `[N, H, W]` `f32` depth tensor (metres, camera-frame z).
pub const DEPTH: &str = "depth";
/// Name of the `[N, S, 10]` `f32` camera-frame motion tensor (`u, v, z, r6, g`).
pub const MOTION: &str = "motion";
/// Name of the `[N, S, 10]` `f32` world-frame motion tensor (`x, y, z, r6, g`).
pub const MOTION_WORLD: &str = "motion_world";

/// The four tensors of a shard, in file order (f32 first, so each starts 4-byte aligned).
const TENSORS: [&str; 4] = [DEPTH, MOTION, MOTION_WORLD, RGB];

/// File name of shard number `i`.
pub(crate) fn shard_file_name(i: usize) -> String {
    format!("shard-{i:05}.safetensors")
}

/// Episodes buffered for the next shard.
#[derive(Debug, Default)]
pub(crate) struct ShardBuffers {
    pub(crate) rgb: Vec<u8>,
    pub(crate) depth: Vec<f32>,
    pub(crate) motion: Vec<f32>,
    pub(crate) motion_world: Vec<f32>,
    pub(crate) episodes: usize,
}

impl ShardBuffers {
    pub(crate) fn clear(&mut self) {
        self.rgb.clear();
        self.depth.clear();
        self.motion.clear();
        self.motion_world.clear();
        self.episodes = 0;
    }
}

/// Shapes of the four tensors of a shard of `n` episodes.
fn shapes(n: usize, image: ImageSize, horizon: usize) -> [(&'static str, Dtype, Vec<usize>); 4] {
    let (h, w) = (image.height, image.width);
    [
        (DEPTH, Dtype::F32, vec![n, h, w]),
        (MOTION, Dtype::F32, vec![n, horizon, POSE_DIM]),
        (MOTION_WORLD, Dtype::F32, vec![n, horizon, POSE_DIM]),
        (RGB, Dtype::U8, vec![n, h, w, 3]),
    ]
}

/// A writer that keeps the CRC-32 of everything written through it.
struct Crc32Writer<W> {
    inner: W,
    hasher: crc32fast::Hasher,
    bytes: u64,
}

impl<W: Write> Write for Crc32Writer<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.hasher.update(&buf[..n]);
        self.bytes += n as u64;
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

fn write_f32s(out: &mut impl Write, values: &[f32]) -> std::io::Result<()> {
    // Little-endian by definition of safetensors, whatever the host.
    let mut chunk = Vec::with_capacity(4 * 4096);
    for block in values.chunks(4096) {
        chunk.clear();
        chunk.extend(block.iter().flat_map(|v| v.to_le_bytes()));
        out.write_all(&chunk)?;
    }
    Ok(())
}

/// Writes `buffers` as `dir/file_name` (through a temporary name, synced, renamed) and
/// returns the file's length and CRC-32.
pub(crate) fn write_shard(
    dir: &Path,
    file_name: &str,
    buffers: &ShardBuffers,
    image: ImageSize,
    horizon: usize,
) -> Result<(u64, u32)> {
    let path = dir.join(file_name);
    let mut offset = 0;
    let mut infos = Vec::with_capacity(4);
    for (name, dtype, shape) in shapes(buffers.episodes, image, horizon) {
        let bytes = shape.iter().product::<usize>() * dtype.bitsize() / 8;
        infos.push((
            name.to_owned(),
            TensorInfo { dtype, shape, data_offsets: (offset, offset + bytes) },
        ));
        offset += bytes;
    }
    let header_error =
        |source: SafeTensorError| DatasetError::ShardHeader { file: path.clone(), source };
    let metadata = Metadata::new(None, infos).map_err(header_error)?;
    let mut header =
        serde_json::to_vec(&metadata).map_err(|e| header_error(SafeTensorError::JsonError(e)))?;
    // Pad the header with spaces to 8 bytes, as the safetensors libraries do, so that
    // the data (and every f32 tensor, since they come first) starts aligned.
    header.resize(header.len().next_multiple_of(8), b' ');

    let mut result = (0, 0);
    read_fs::write_atomic_with(&path, |temp: &Path| -> Result<()> {
        let file = File::create_new(temp).map_err(DatasetError::io(temp))?;
        let mut out = Crc32Writer {
            inner: BufWriter::with_capacity(1 << 20, file),
            hasher: crc32fast::Hasher::new(),
            bytes: 0,
        };
        let written = (|| -> std::io::Result<()> {
            out.write_all(&(header.len() as u64).to_le_bytes())?;
            out.write_all(&header)?;
            write_f32s(&mut out, &buffers.depth)?;
            write_f32s(&mut out, &buffers.motion)?;
            write_f32s(&mut out, &buffers.motion_world)?;
            out.write_all(&buffers.rgb)?;
            out.flush()
        })();
        written.map_err(DatasetError::io(temp))?;
        let Crc32Writer { inner, hasher, bytes } = out;
        inner
            .into_inner()
            .map_err(|e| DatasetError::Io { path: temp.to_path_buf(), source: e.into_error() })?;
        result = (bytes, hasher.finalize());
        Ok(())
    })?;
    Ok(result)
}

/// How a shard's bytes are held.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShardAccess {
    /// Memory-mapped (training, inference): no copy, but the file must not be truncated
    /// while it is open (the process would get SIGBUS; see docs/dataset-format.md).
    Map,
    /// Read into memory (validation): a file that changes afterwards cannot hurt.
    Read,
}

/// A shard's bytes: a map, or an owned buffer of `u32`s (so that it is 4-byte aligned for
/// the f32 tensors) and the length in bytes.
#[derive(Debug)]
enum Bytes {
    Mapped(Mmap),
    Owned(Vec<u32>, usize),
}

impl std::ops::Deref for Bytes {
    type Target = [u8];

    fn deref(&self) -> &[u8] {
        match self {
            Bytes::Mapped(map) => map,
            // SAFETY: the buffer holds at least `len` initialised bytes (`read_owned`
            // filled them), u8 has no alignment requirement, and the slice borrows `self`.
            Bytes::Owned(words, len) => unsafe {
                std::slice::from_raw_parts(words.as_ptr().cast::<u8>(), *len)
            },
        }
    }
}

/// Reads exactly `len` bytes of `file` into an aligned buffer; a file that is shorter
/// (truncated since its length was checked) is an error, not a crash.
fn read_owned(file: &mut File, len: u64, path: &Path) -> Result<Bytes> {
    use std::io::Read;
    let len = usize::try_from(len).map_err(|_| DatasetError::ShardLength {
        file: path.to_path_buf(),
        expected: len,
        found: len,
    })?;
    let mut words = vec![0u32; len.div_ceil(4)];
    // SAFETY: the u32 buffer spans at least `len` bytes, every byte pattern is a valid u32,
    // and this mutable byte view is the only one while it lives.
    let buffer = unsafe { std::slice::from_raw_parts_mut(words.as_mut_ptr().cast::<u8>(), len) };
    file.read_exact(buffer).map_err(DatasetError::io(path))?;
    Ok(Bytes::Owned(words, len))
}

/// Fails when a shard's JSON header names a tensor (or any key) twice: the safetensors
/// parser would keep the last one silently.
fn check_unique_header_keys(bytes: &[u8], path: &Path) -> Result<()> {
    let Some(len) = bytes.get(..8).map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
    else {
        return Ok(()); // Too short: the safetensors parser reports it.
    };
    let Some(header) =
        usize::try_from(len).ok().and_then(|n| n.checked_add(8)).and_then(|end| bytes.get(8..end))
    else {
        return Ok(()); // A length past the end: the safetensors parser reports it.
    };
    crate::json::check_unique_keys(header)
        .map_err(|detail| DatasetError::DuplicateKey { path: path.to_path_buf(), detail })
}

/// Fails when the shard at `path` is a symlink whose target lies outside `dir`: a dataset
/// is one directory, and a link out of it would let a manifest read any file.
fn check_inside(path: &Path, dir: &Path) -> Result<()> {
    let is_link = std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_symlink());
    if !is_link {
        return Ok(());
    }
    let target = std::fs::canonicalize(path).map_err(DatasetError::io(path))?;
    let root = std::fs::canonicalize(dir).map_err(DatasetError::io(dir))?;
    if target.starts_with(&root) {
        Ok(())
    } else {
        Err(DatasetError::ShardOutsideDataset { file: path.to_path_buf(), target })
    }
}

/// An open shard: its memory map and where each tensor's bytes lie in it.
#[derive(Debug)]
pub(crate) struct Shard {
    pub(crate) path: PathBuf,
    map: Bytes,
    episodes: usize,
    image: ImageSize,
    horizon: usize,
    ranges: HashMap<&'static str, Range<usize>>,
}

impl Shard {
    /// Maps `path` and checks that it holds exactly the four tensors, with the dtypes
    /// and the shapes that `episodes`, `image` and `horizon` imply, and `expected_bytes`
    /// bytes.
    pub(crate) fn open(
        dir: &Path,
        path: PathBuf,
        expected_bytes: u64,
        episodes: usize,
        image: ImageSize,
        horizon: usize,
        access: ShardAccess,
    ) -> Result<Shard> {
        if cfg!(target_endian = "big") {
            return Err(DatasetError::BigEndianHost);
        }
        let mut file = match read_fs::open_regular(&path) {
            Ok(f) => f,
            Err(read_fs::FsError::Io { source, .. })
                if source.kind() == std::io::ErrorKind::NotFound =>
            {
                return Err(DatasetError::MissingShard { file: path });
            }
            Err(e) => return Err(e.into()),
        };
        check_inside(&path, dir)?;
        let found = file.metadata().map_err(DatasetError::io(&path))?.len();
        if found != expected_bytes {
            return Err(DatasetError::ShardLength { file: path, expected: expected_bytes, found });
        }
        if found < 8 {
            // Mapping an empty file fails on some systems; this is the same diagnosis.
            return Err(DatasetError::ShardHeader {
                file: path,
                source: SafeTensorError::HeaderTooSmall,
            });
        }
        let map = match access {
            // SAFETY: the map is read-only. Like every reader of memory-mapped files, we
            // rely on nobody truncating or rewriting the shard while the dataset is open
            // (docs/dataset-format.md says so); the writer never does (it writes new files
            // and renames them into place).
            ShardAccess::Map => {
                Bytes::Mapped(unsafe { Mmap::map(&file) }.map_err(DatasetError::io(&path))?)
            }
            ShardAccess::Read => read_owned(&mut file, found, &path)?,
        };
        let (header_len, metadata) = SafeTensors::read_metadata(&map)
            .map_err(|source| DatasetError::ShardHeader { file: path.clone(), source })?;
        // After the parser accepted the header, so that this reports only repeated keys.
        check_unique_header_keys(&map, &path)?;
        let data_start = 8 + header_len;
        let stored = metadata.tensors();
        if let Some(name) = stored.keys().find(|name| !TENSORS.contains(&name.as_str())) {
            return Err(DatasetError::UnexpectedTensor { file: path, tensor: name.clone() });
        }
        let mut ranges = HashMap::new();
        for (name, dtype, shape) in shapes(episodes, image, horizon) {
            let Some(info) = stored.get(name) else {
                return Err(DatasetError::MissingTensor { file: path, tensor: name });
            };
            if info.dtype != dtype {
                return Err(DatasetError::TensorDtype {
                    file: path,
                    tensor: name,
                    expected: if dtype == Dtype::U8 { "U8" } else { "F32" },
                    found: format!("{:?}", info.dtype),
                });
            }
            if info.shape != shape {
                return Err(DatasetError::TensorShape {
                    file: path,
                    tensor: name,
                    expected: shape,
                    found: info.shape.clone(),
                });
            }
            let range = data_start + info.data_offsets.0..data_start + info.data_offsets.1;
            if dtype == Dtype::F32 && !(map.as_ptr() as usize + range.start).is_multiple_of(4) {
                return Err(DatasetError::MisalignedTensor {
                    file: path,
                    tensor: name,
                    offset: range.start,
                });
            }
            ranges.insert(name, range);
        }
        Ok(Shard { path, map, episodes, image, horizon, ranges })
    }

    fn bytes(&self, tensor: &'static str) -> &[u8] {
        &self.map[self.ranges[tensor].clone()]
    }

    fn floats(&self, tensor: &'static str) -> &[f32] {
        let bytes = self.bytes(tensor);
        // SAFETY: `open` checked that this f32 tensor's start is 4-byte aligned, its
        // length is a whole number of f32s (safetensors checks size = elements x 4), the
        // host is little-endian like the file, and every bit pattern is a valid f32. The
        // slice borrows the map, which outlives it.
        unsafe { std::slice::from_raw_parts(bytes.as_ptr().cast::<f32>(), bytes.len() / 4) }
    }

    /// `[N, H, W, 3]` colours.
    pub(crate) fn rgb(&self) -> ArrayView4<'_, u8> {
        let ImageSize { height, width } = self.image;
        ArrayView4::from_shape((self.episodes, height, width, 3), self.bytes(RGB))
            .expect("shape checked at open")
    }

    /// `[N, H, W]` depths in metres.
    pub(crate) fn depth(&self) -> ArrayView3<'_, f32> {
        let ImageSize { height, width } = self.image;
        ArrayView3::from_shape((self.episodes, height, width), self.floats(DEPTH))
            .expect("shape checked at open")
    }

    /// `[N, S, 10]` camera-frame (`tensor` = [`MOTION`]) or world-frame
    /// ([`MOTION_WORLD`]) motions.
    pub(crate) fn motion(&self, tensor: &'static str) -> ArrayView3<'_, f32> {
        ArrayView3::from_shape((self.episodes, self.horizon, POSE_DIM), self.floats(tensor))
            .expect("shape checked at open")
    }

    /// CRC-32 of the whole file.
    pub(crate) fn crc32(&self) -> u32 {
        crc32fast::hash(&self.map)
    }
}
