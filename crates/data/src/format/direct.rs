//! Frame reads that bypass libhdf5: where each frame's bytes lie in the file is looked up once
//! through HDF5, after which a frame is one `pread` (plus, for compressed files, one inflate in
//! Rust) with no HDF5 call at all.
//!
//! Why: hdf5-metno serialises every HDF5 call, chunk decompression included, behind one
//! process-wide mutex, so a multi-threaded loader decoding frames through HDF5 runs one frame at a
//! time. Reading the stored bytes ourselves lets the loader's threads decode in parallel.
//!
//! Two storage layouts are served, which between them cover our files and LIBERO's:
//! - contiguous, unfiltered (`scripts/create_dataset.py` writes images this way): frame `t` is
//!   `frame_bytes` at `offset + t * frame_bytes`;
//! - chunked one frame per chunk (`[1, H, W, 3]`, what `vla datagen` writes), with a filter
//!   pipeline of deflate and/or shuffle (shuffle is the identity on 1-byte elements): frame `t`
//!   is the chunk at `(t, 0, 0, 0)`, inflated.
//!
//! Anything else (other chunk shapes, other filters, a chunk written with a filter skipped,
//! compact storage, unallocated chunks) returns `None` from [`FrameIndex::build`] and the reader
//! keeps using HDF5 for that dataset.
use std::fs::File;
use std::os::unix::fs::FileExt;
use std::path::Path;

use hdf5::filters::Filter;
use hdf5::Dataset;

use super::error::{FormatError, Result};

/// Where the frames of one `[T, H, W, 3]` u8 dataset are stored.
#[derive(Debug, Clone)]
pub(crate) enum FrameIndex {
    Contiguous { offset: u64, frame_bytes: usize },
    Deflated { chunks: Vec<(u64, usize)>, frame_bytes: usize },
    Raw { chunks: Vec<u64>, frame_bytes: usize },
}

/// HADDR_UNDEF: an address HDF5 has not allocated.
const UNDEFINED: u64 = u64::MAX;

impl FrameIndex {
    /// Looks up the storage of `ds` (`len` frames of `frame_bytes` each), or `None` when the
    /// layout is not one this module reads (see the module docs).
    pub(crate) fn build(ds: &Dataset, len: usize, frame_bytes: usize) -> Option<Self> {
        let filters = ds.filters();
        if ds.is_chunked() {
            let chunk = ds.chunk()?;
            if chunk.len() != 4 || chunk[0] != 1 || chunk[1..].iter().product::<usize>() != frame_bytes {
                return None;
            }
            let mut deflate = false;
            for f in &filters {
                match f {
                    Filter::Deflate(_) => deflate = true,
                    Filter::Shuffle => {}
                    _ => return None,
                }
            }
            let mut chunks = Vec::with_capacity(len);
            for t in 0..len {
                let (mask, addr, size) = chunk_at(ds, t)?;
                if mask != 0 || addr == UNDEFINED || size == 0 || (!deflate && size != frame_bytes) {
                    return None;
                }
                chunks.push((addr, size));
            }
            Some(if deflate {
                Self::Deflated { chunks, frame_bytes }
            } else {
                Self::Raw { chunks: chunks.into_iter().map(|c| c.0).collect(), frame_bytes }
            })
        } else {
            if !filters.is_empty() || ds.layout() != hdf5::dataset::Layout::Contiguous {
                return None;
            }
            let offset = ds.offset()?;
            (offset != UNDEFINED).then_some(Self::Contiguous { offset, frame_bytes })
        }
    }

    /// What the reader uses for this dataset, for diagnostics and tests.
    pub(crate) fn kind(&self) -> &'static str {
        match self {
            Self::Contiguous { .. } => "contiguous",
            Self::Deflated { .. } => "deflate-chunks",
            Self::Raw { .. } => "raw-chunks",
        }
    }

    /// The raw (stored-convention) bytes of frame `t` (`t` already range-checked), read from
    /// `file`; `path` and `obj` name the dataset in errors.
    pub(crate) fn read(&self, file: &File, t: usize, path: &Path, obj: &str) -> Result<Vec<u8>> {
        let bytes_at = |addr: u64, len: usize| -> Result<Vec<u8>> {
            let mut out = vec![0u8; len];
            file.read_exact_at(&mut out, addr).map_err(|e| FormatError::io(path, e))?;
            Ok(out)
        };
        match self {
            Self::Contiguous { offset, frame_bytes } => bytes_at(offset + (t * frame_bytes) as u64, *frame_bytes),
            Self::Raw { chunks, frame_bytes } => bytes_at(chunks[t], *frame_bytes),
            Self::Deflated { chunks, frame_bytes } => {
                let (addr, size) = chunks[t];
                inflate(&bytes_at(addr, size)?, *frame_bytes)
                    .map_err(|d| FormatError::bad_value(path, obj, format!("frame {t}: {d}")))
            }
        }
    }
}

/// (filter mask, address, stored size) of the chunk holding frame `t`.
fn chunk_at(ds: &Dataset, t: usize) -> Option<(u32, u64, usize)> {
    use hdf5_sys::h5d::H5Dget_chunk_info_by_coord;
    let coord: [hdf5_sys::h5::hsize_t; 4] = [t as _, 0, 0, 0];
    let (mut mask, mut addr, mut size) = (0u32, 0u64, 0u64);
    let id = ds.id();
    // SAFETY: `coord` has one entry per dimension of the (4-D, checked by the caller) dataset
    // and the three out-pointers are valid for the call; the HDF5 lock is held around it.
    let rc =
        hdf5::sync::sync(|| unsafe { H5Dget_chunk_info_by_coord(id, coord.as_ptr(), &mut mask, &mut addr, &mut size) });
    (rc >= 0).then_some((mask, addr, size as usize))
}

/// Inflates one zlib stream (HDF5's deflate filter) that must hold exactly `len` bytes.
pub(crate) fn inflate(packed: &[u8], len: usize) -> std::result::Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(len);
    let mut z = flate2::Decompress::new(true);
    match z.decompress_vec(packed, &mut out, flate2::FlushDecompress::Finish) {
        Ok(flate2::Status::StreamEnd) if out.len() == len => Ok(out),
        Ok(_) => Err(format!(
            "compressed chunk does not inflate to {len} bytes (got {} of a truncated or longer stream)",
            out.len()
        )),
        Err(e) => Err(format!("corrupt compressed chunk: {e}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn inflate_checks_the_length_and_the_stream() {
        let data: Vec<u8> = (0..1000u32).map(|i| (i * 7 % 251) as u8).collect();
        let mut enc = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::new(4));
        enc.write_all(&data).unwrap();
        let packed = enc.finish().unwrap();
        assert_eq!(inflate(&packed, 1000).unwrap(), data);
        assert!(inflate(&packed, 999).is_err());
        assert!(inflate(&packed[..packed.len() / 2], 1000).is_err());
        let mut junk = packed.clone();
        junk[3] ^= 0xff;
        junk[5] ^= 0xff;
        assert!(inflate(&junk, 1000).is_err());
    }
}
