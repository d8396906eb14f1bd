//! ZIP compression of EXR blocks (`ZIP` and `ZIPS`) by libdeflate, at level 4 as the
//! OpenEXR library writes it by default.
//!
//! The exr crate compresses with miniz_oxide at the same level; libdeflate gives files of
//! about the same size (+0.1% and +1.3% on the denoised checker and room frames) in less
//! time (`cargo bench --bench denoise -- io/`: the ZIP frame's read and write, 117–118 ms
//! before, 83–88 ms with it).
//! A block is OpenEXR's: its little-endian bytes split into the even and the odd ones, each
//! byte then replaced by its difference to the one before plus 128, and that zlib-wrapped;
//! a block that would not get smaller is stored raw, as the format asks. Any other
//! compression (and a big-endian machine) is left to the exr crate.

use exr::block::chunk::{
    Chunk, CompressedBlock, CompressedScanLineBlock, CompressedTileBlock, TileCoordinates,
};
use exr::block::UncompressedBlock;
use exr::error::{Error, Result};
use exr::meta::header::Header;
use exr::meta::BlockDescription;
use exr::prelude::Compression;
use std::cell::RefCell;

/// OpenEXR's default zlib level.
const LEVEL: i32 = 4;

thread_local! {
    /// Each thread's compressor (its tables, a fixed size), made once.
    static DEFLATE: RefCell<Option<libdeflater::Compressor>> = const { RefCell::new(None) };
}

/// `block` compressed as its layer says: ZIP here, anything else by the exr crate.
pub(super) fn compress_block(headers: &[Header], block: UncompressedBlock) -> Result<Chunk> {
    let header = &headers[block.index.layer];
    if cfg!(target_endian = "big")
        || !matches!(header.compression, Compression::ZIP1 | Compression::ZIP16)
    {
        return block.compress_to_chunk(headers);
    }
    let UncompressedBlock { index, data } = block;
    let expected = header.channels.bytes_per_pixel * index.pixel_size.area();
    if data.len() != expected {
        return Err(Error::Invalid(
            format!(
                "decompressed block byte size mismatch: expected {expected} bytes but got {} bytes",
                data.len()
            )
            .into(),
        ));
    }
    let coordinates = TileCoordinates {
        tile_index: index.pixel_position / header.max_block_pixel_size(),
        level_index: index.level,
    };
    header
        .get_absolute_block_pixel_coordinates(coordinates)?
        .validate(Some(header.layer_size))?;
    // native is little-endian here: the block's bytes are those the file stores
    let compressed = deflate(&data)?;
    let compressed_pixels_le = if compressed.len() < data.len() {
        compressed
    } else {
        data
    };
    let compressed_block = match header.blocks {
        BlockDescription::ScanLines => CompressedBlock::ScanLine(CompressedScanLineBlock {
            y_coordinate: i32::try_from(index.pixel_position.y())
                .ok()
                .and_then(|y| y.checked_add(header.own_attributes.layer_position.y()))
                .ok_or_else(|| Error::Invalid("pixel index too large".into()))?,
            compressed_pixels_le,
        }),
        BlockDescription::Tiles(_) => CompressedBlock::Tile(CompressedTileBlock {
            coordinates,
            compressed_pixels_le,
        }),
    };
    Ok(Chunk {
        layer_index: index.layer,
        compressed_block,
    })
}

/// OpenEXR's predictor on `le`, then zlib.
fn deflate(le: &[u8]) -> Result<Vec<u8>> {
    let mut predicted = Vec::with_capacity(le.len());
    predict(le, &mut predicted);
    DEFLATE.with(|cell| {
        let mut cell = cell.borrow_mut();
        let compressor = cell.get_or_insert_with(|| {
            let level = libdeflater::CompressionLvl::new(LEVEL).expect("a valid level");
            libdeflater::Compressor::new(level)
        });
        let mut out = vec![0; compressor.zlib_compress_bound(predicted.len())];
        let n = compressor
            .zlib_compress(&predicted, &mut out)
            .map_err(|_| Error::Invalid("pixels cannot be compressed (ZIP)".into()))?;
        out.truncate(n);
        Ok(out)
    })
}

/// The even bytes of `le`, then the odd ones, each as its difference to the byte before
/// it plus 128 (the first as it is).
fn predict(le: &[u8], out: &mut Vec<u8>) {
    out.clear();
    out.extend(le.iter().step_by(2));
    out.extend(le.iter().skip(1).step_by(2));
    let mut previous = out.first().copied().unwrap_or(0);
    for v in out.iter_mut().skip(1) {
        let here = *v;
        *v = here.wrapping_sub(previous).wrapping_add(128);
        previous = here;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The predictor as OpenEXR's ImfZip.cpp states it, index by index.
    fn predict_slow(le: &[u8]) -> Vec<u8> {
        let n = le.len();
        let mut t = vec![0u8; n];
        let (mut a, mut b) = (0, n.div_ceil(2));
        let mut i = 0;
        loop {
            if i < n {
                t[a] = le[i];
                a += 1;
                i += 1;
            } else {
                break;
            }
            if i < n {
                t[b] = le[i];
                b += 1;
                i += 1;
            } else {
                break;
            }
        }
        for k in (1..n).rev() {
            t[k] = (i32::from(t[k]) - i32::from(t[k - 1]) + 128 + 256) as u8;
        }
        t
    }

    #[test]
    fn the_predictor_is_openexrs() {
        let mut out = Vec::new();
        for n in [0usize, 1, 2, 3, 16, 17, 1000, 1001] {
            let le: Vec<u8> = (0..n)
                .map(|i| (i * 97 % 251) as u8 ^ (i >> 3) as u8)
                .collect();
            predict(&le, &mut out);
            assert_eq!(out, predict_slow(&le), "{n} bytes");
        }
    }
}
