//! EXR pixel blocks decompressed and compressed on the caller's thread pool.
//!
//! The exr crate's own parallel reader and writer each start a thread pool of their own,
//! as many threads as the machine has cores whatever `--threads` says, once per file (and
//! once per frame being read when several are read at a time). Here the blocks are read
//! from the file in order, handed to the current rayon pool (the command's `--threads`) a
//! few per thread at a time, and put into the image (or written to the file) in order
//! again: the decoded image is the exr crate's, and the written bytes are those of its
//! sequential writer for every compression but ZIP, which [`super::zip`] compresses.

use super::exr::SampleType;
use exr::block::chunk::Chunk;
use exr::block::chunk::TileCoordinates;
use exr::block::lines::LineIndex;
use exr::block::lines::LineRef;
use exr::block::reader::ChunksReader;
use exr::block::writer::ChunksWriter;
use exr::block::{BlockIndex, UncompressedBlock};
use exr::error::{Result, UnitResult};
use exr::image::read::any_channels::{ReadAnyChannels, ReadSamples, SamplesReader};
use exr::image::read::image::{LayersReader, ReadLayers};
use exr::image::read::layers::ReadChannels;
use exr::image::read::samples::{FlatSamplesReader, ReadFlatSamples};
use exr::image::write::layers::{LayersWriter, WritableLayers};
use exr::image::write::samples::{SamplesWriter, WritableSamples};
use exr::image::FlatImage;
use exr::meta::attribute::ChannelDescription;
use exr::meta::header::Header;
use exr::meta::MetaData;
use exr::prelude::{f16, FlatSamples};
use std::cell::Cell;
use std::collections::{BTreeMap, HashMap};
use std::io::{Read, Seek, Write};
use std::sync::Mutex;

/// Blocks being (de)compressed or waiting to be put in place at any time: one for each
/// thread and two more, as the exr crate's own parallel reader and writer keep. Each is
/// held raw and compressed (ZIP adds a predicted copy while it compresses): within the
/// `4 (threads + 2)` blocks that [`super::exr`]'s memory estimate allows.
fn window() -> usize {
    rayon::current_num_threads() + 2
}

/// A file's compressed blocks, each as it was read, by the block it decompresses to: what
/// the channels the filter does not change are written back from ([`Held`]), in a
/// file's compressed size rather than as decoded samples.
#[derive(Debug)]
pub(crate) struct Compressed {
    /// The file's headers, which the blocks decompress with.
    pub(crate) meta: MetaData,
    pub(crate) blocks: HashMap<BlockIndex, Chunk>,
}

/// Per layer of a file, how [`decode_keeping`] reads it: `None` decodes every channel and
/// keeps no block; `Some(channels)` keeps the layer's compressed blocks and decodes only
/// the channels marked (per channel, in its list's order), leaving the others an empty
/// list of their type. Layers past its end are read as `None`.
pub(crate) type Plan = [Option<Vec<bool>>];

/// Decodes every layer and attribute of the file at its largest resolution level, as
/// `exr::prelude::read()...all_layers().all_attributes().pedantic()` does, every channel
/// or those `plan` names, with the compressed blocks, as read, of the layers `plan` keeps.
pub(crate) fn decode_keeping(
    file: impl Read + Seek + Send,
    plan: &Plan,
) -> Result<(FlatImage, Compressed)> {
    let pedantic = true;
    let chunks = exr::block::read(file, pedantic)?;
    let template = ReadAnyChannels {
        read_samples: Chosen {
            plan,
            next: Cell::new((0, 0)),
        },
    }
    .all_layers();
    let mut layers = template.create_layers_reader(chunks.headers())?;
    let attributes = chunks
        .headers()
        .first()
        .ok_or_else(|| exr::error::Error::Invalid("at least one layer is required".into()))?
        .shared_attributes
        .clone();
    let mut chunks = chunks.filter_chunks(pedantic, |meta, tile, block| {
        layers.filter_block(meta, tile, block)
    })?;
    let meta = chunks.meta_data().clone();
    let keeps: Vec<bool> = (0..meta.headers.len())
        .map(|i| matches!(plan.get(i), Some(Some(_))))
        .collect();
    let mut blocks = HashMap::new();
    in_order(
        parallel(&meta.headers),
        || chunks.next(),
        |chunk| {
            let kept = keeps.get(chunk.layer_index).copied().unwrap_or(false);
            let kept = kept.then(|| chunk.clone());
            Ok((
                UncompressedBlock::decompress_chunk(chunk, &meta, pedantic)?,
                kept,
            ))
        },
        |(block, kept)| {
            if let Some(chunk) = kept {
                blocks.insert(block.index, chunk);
            }
            layers.read_block(&meta.headers, block)
        },
    )?;
    let image = exr::image::Image {
        attributes,
        layer_data: layers.into_layers(),
    };
    Ok((image, Compressed { meta, blocks }))
}

/// [`decode_keeping`] with no compressed block kept.
pub(crate) fn decode(file: impl Read + Seek + Send) -> Result<FlatImage> {
    Ok(decode_keeping(file, &[])?.0)
}

/// The exr crate's flat samples reader for the channels a [`Plan`] decodes, and none for
/// the others. The crate asks for one reader per channel, layer after layer in the file's
/// order, each channel in its list's order: `next` is the layer and channel asked for
/// next, checked against the header and channel it is asked with.
struct Chosen<'p> {
    plan: &'p Plan,
    next: Cell<(usize, usize)>,
}

/// A channel's samples being read, or an empty list of its type for one not decoded.
enum ChosenReader {
    Read(FlatSamplesReader),
    Skip(FlatSamples),
}

impl ReadSamples for Chosen<'_> {
    type Reader = ChosenReader;

    fn create_sample_reader(
        &self,
        header: &Header,
        channel: &ChannelDescription,
    ) -> Result<ChosenReader> {
        let list = &header.channels.list;
        let (layer, index) = self.next.get();
        if list.get(index) != Some(channel) {
            return Err(exr::error::Error::Invalid(
                "channels asked for out of the file's order".into(),
            ));
        }
        self.next.set(if index + 1 == list.len() {
            (layer + 1, 0)
        } else {
            (layer, index + 1)
        });
        let read = match self.plan.get(layer) {
            Some(Some(chosen)) => {
                if chosen.len() != list.len() {
                    return Err(exr::error::Error::Invalid(
                        "a plan for another layer's channels".into(),
                    ));
                }
                chosen[index]
            }
            _ => true,
        };
        Ok(if read {
            ChosenReader::Read(ReadFlatSamples.create_sample_reader(header, channel)?)
        } else {
            ChosenReader::Skip(match channel.sample_type {
                exr::meta::attribute::SampleType::F16 => FlatSamples::F16(Vec::new()),
                exr::meta::attribute::SampleType::F32 => FlatSamples::F32(Vec::new()),
                exr::meta::attribute::SampleType::U32 => FlatSamples::U32(Vec::new()),
            })
        })
    }
}

impl SamplesReader for ChosenReader {
    type Samples = FlatSamples;

    fn filter_block(&self, tile: TileCoordinates) -> bool {
        match self {
            ChosenReader::Read(r) => r.filter_block(tile),
            // the largest level, as the flat reader takes
            ChosenReader::Skip(_) => tile.level_index == exr::math::Vec2(0, 0),
        }
    }

    fn read_line(&mut self, line: LineRef<'_>) -> UnitResult {
        match self {
            ChosenReader::Read(r) => r.read_line(line),
            ChosenReader::Skip(_) => Ok(()),
        }
    }

    fn into_samples(self) -> FlatSamples {
        match self {
            ChosenReader::Read(r) => r.into_samples(),
            ChosenReader::Skip(s) => s,
        }
    }
}

/// Layers whose channels other than the given ones ([`Given`]) stand empty in the file
/// being written and come from its source's compressed blocks ([`Compressed`]), which
/// have the same geometry: per layer of the file, whether it is one.
pub(crate) struct Held<'a> {
    pub(crate) compressed: &'a Compressed,
    pub(crate) layers: &'a [bool],
}

/// Channels of one layer that are written from planes given beside the file instead of
/// from its own samples: the image being written, which is then not copied into the file
/// first (the io bench's uncompressed read and write took 71 ms with that copy, 54–60 ms
/// without, README "Speed").
pub(crate) struct Given<'a> {
    /// The layer's index in the file.
    pub(crate) layer: usize,
    /// Per channel of the layer (in its list's order): the plane it is written from, row
    /// after row over the layer's size, and the type it is stored as. The channel's own
    /// samples must then be an empty list of that type, which the headers are made from.
    pub(crate) planes: Vec<Option<(&'a [f32], SampleType)>>,
}

/// Writes `file` as `file.write().non_parallel().to_buffered(out)` does, the blocks in the
/// order of each layer's line order: to the byte, but for ZIP blocks ([`super::zip`]). The
/// channels in `given` are written from its planes (half values as [`to_half`] makes them).
pub(crate) fn encode(
    file: &FlatImage,
    given: Option<&Given>,
    held: Option<&Held>,
    out: impl Write + Seek + Send,
) -> UnitResult {
    let headers = file.layer_data.infer_headers(&file.attributes);
    let layers = file.layer_data.create_writer(&headers);
    exr::block::write(out, headers, true, |meta, writer| {
        let mut order = meta.enumerate_ordered_header_block_indices();
        in_order(
            parallel(&meta.headers),
            || order.next().map(Ok),
            |(index_in_header, index)| {
                let header = &meta.headers[index.layer];
                let given = given.filter(|g| g.layer == index.layer);
                let data = match (held.filter(|h| h.layers[index.layer]), given) {
                    (Some(held), given) => from_held(held, header, given, index)?,
                    (None, Some(given)) => extract_given(file, header, given, index),
                    (None, None) => layers.extract_uncompressed_block(&meta.headers, index),
                };
                let block = UncompressedBlock { index, data };
                Ok((
                    index_in_header,
                    super::zip::compress_block(&meta.headers, block)?,
                ))
            },
            |(index_in_header, chunk)| writer.write_chunk(index_in_header, chunk),
        )
    })
}

/// The uncompressed bytes of a block of `given`'s layer, as the exr crate lays them out
/// (each line of the block, and within it each channel's samples in native byte order):
/// the given channels from their planes, the others from the file's samples.
fn extract_given(file: &FlatImage, header: &Header, given: &Given, index: BlockIndex) -> Vec<u8> {
    let width = header.layer_size.width();
    let channels = &file.layer_data[index.layer].channel_data.list;
    UncompressedBlock::collect_block_data_from_lines(&header.channels, index, |line| {
        let at = &line.location;
        match given.planes[at.channel] {
            Some((plane, ty)) => {
                let start = at.position.y() * width + at.position.x();
                put_line(&plane[start..][..at.sample_count], ty, line.value);
            }
            None => channels[at.channel]
                .sample_data
                .create_samples_writer(header)
                .extract_line(line),
        }
    })
}

/// The uncompressed bytes of a block of a layer written from its source's compressed
/// blocks ([`Held`]): the source's block of the same place, decompressed, with the lines of
/// the `given` channels written from their planes.
fn from_held(
    held: &Held,
    header: &Header,
    given: Option<&Given>,
    index: BlockIndex,
) -> Result<Vec<u8>> {
    let chunk =
        held.compressed.blocks.get(&index).ok_or_else(|| {
            exr::error::Error::Invalid("a block the source file did not have".into())
        })?;
    let block = UncompressedBlock::decompress_chunk(chunk.clone(), &held.compressed.meta, true)?;
    if block.index != index {
        return Err(exr::error::Error::Invalid(
            "a source block of another geometry".into(),
        ));
    }
    let mut data = block.data;
    if let Some(given) = given {
        let width = header.layer_size.width();
        for (bytes, line) in LineIndex::lines_in_block(index, &header.channels) {
            if let Some((plane, ty)) = given.planes[line.channel] {
                let start = line.position.y() * width + line.position.x();
                put_line(&plane[start..][..line.sample_count], ty, &mut data[bytes]);
            }
        }
    }
    Ok(data)
}

/// The samples of the `channels` (their indices in the layer's list, each 16- or 32-bit
/// float) of layer `layer`, as float planes, decompressed from its kept blocks, a few at a
/// time on the current rayon pool: a render pass read from a layer whose decoded samples
/// were let go. Every block of the layer must have been kept.
pub(crate) fn channels_from_blocks(
    compressed: &Compressed,
    layer: usize,
    channels: &[usize],
) -> Result<Vec<Vec<f32>>> {
    let meta = &compressed.meta;
    let header = meta
        .headers
        .get(layer)
        .ok_or_else(|| exr::error::Error::Invalid("a layer the source file did not have".into()))?;
    let width = header.layer_size.width();
    let pixels = width * header.layer_size.height();
    let mut types = Vec::with_capacity(channels.len());
    for &c in channels {
        types.push(match header.channels.list.get(c).map(|c| c.sample_type) {
            Some(exr::meta::attribute::SampleType::F16) => SampleType::F16,
            Some(exr::meta::attribute::SampleType::F32) => SampleType::F32,
            _ => {
                return Err(exr::error::Error::Invalid(
                    "a float channel the layer does not have".into(),
                ))
            }
        });
    }
    let mut indices: Vec<&BlockIndex> = compressed
        .blocks
        .keys()
        .filter(|b| b.layer == layer)
        .collect();
    // in the file's own order of places (the map has none), for the same work every run
    indices.sort_by_key(|b| (b.pixel_position.y(), b.pixel_position.x()));
    let mut covered = 0;
    let mut planes = vec![vec![0.0f32; pixels]; channels.len()];
    let mut next = indices.into_iter();
    in_order(
        parallel(&meta.headers),
        || next.next().map(Ok),
        |index| {
            let chunk = compressed.blocks[index].clone();
            let block = UncompressedBlock::decompress_chunk(chunk, meta, true)?;
            if block.index != *index {
                return Err(exr::error::Error::Invalid(
                    "a source block of another geometry".into(),
                ));
            }
            Ok(block)
        },
        |block| {
            covered += block.index.pixel_size.area();
            for (bytes, line) in LineIndex::lines_in_block(block.index, &header.channels) {
                if let Some(k) = channels.iter().position(|&c| c == line.channel) {
                    let start = line.position.y() * width + line.position.x();
                    let values = &mut planes[k][start..][..line.sample_count];
                    get_line(&block.data[bytes], types[k], values);
                }
            }
            Ok(())
        },
    )?;
    if covered != pixels {
        return Err(exr::error::Error::Invalid(
            "blocks that do not cover the layer".into(),
        ));
    }
    Ok(planes)
}

/// Samples of type `ty` in native byte order, from `bytes`, into `values` (as long as
/// they): [`put_line`]'s reverse.
fn get_line(bytes: &[u8], ty: SampleType, values: &mut [f32]) {
    match ty {
        SampleType::F32 => bytes
            .chunks_exact(4)
            .zip(values)
            .for_each(|(b, v)| *v = f32::from_ne_bytes([b[0], b[1], b[2], b[3]])),
        SampleType::F16 => bytes
            .chunks_exact(2)
            .zip(values)
            .for_each(|(b, v)| *v = f16::from_ne_bytes([b[0], b[1]]).to_f32()),
    }
}

/// `values` as samples of type `ty` in native byte order, into `bytes` (as long as they).
fn put_line(values: &[f32], ty: SampleType, bytes: &mut [u8]) {
    match ty {
        SampleType::F32 => bytes
            .chunks_exact_mut(4)
            .zip(values)
            .for_each(|(b, v)| b.copy_from_slice(&v.to_ne_bytes())),
        SampleType::F16 => bytes
            .chunks_exact_mut(2)
            .zip(values)
            .for_each(|(b, &v)| b.copy_from_slice(&to_half(v).to_ne_bytes())),
    }
}

/// The largest finite half-float value.
const F16_MAX: f32 = 65504.0;

/// A value stored as half: a finite one beyond half's range becomes its largest finite
/// value (±65504), not infinity.
fn to_half(v: f32) -> f16 {
    f16::from_f32(if v.is_finite() {
        v.clamp(-F16_MAX, F16_MAX)
    } else {
        v
    })
}

/// Whether the blocks are worth handing out to threads: not when no part is compressed,
/// as the exr crate decides too (each block is then only copied, and copies on several
/// threads measured slower here than on one).
fn parallel(headers: &[exr::meta::header::Header]) -> bool {
    headers
        .iter()
        .any(|h| h.compression != exr::prelude::Compression::Uncompressed)
}

/// What [`in_order`]'s tasks share.
struct Line<P, C, U> {
    produce: P,
    consume: C,
    /// Items taken from `produce`.
    taken: usize,
    /// `produce` has ended (or failed): nothing more is taken.
    ended: bool,
    /// Results handed to `consume` (or failed).
    given: usize,
    /// Results waiting for those before them, by index.
    ready: BTreeMap<usize, Result<U>>,
    /// The first error in item order; nothing more is taken once there is one.
    failed: Option<exr::error::Error>,
}

/// Takes items from `produce` in order, runs `work` on each as a task of the current rayon
/// pool, at most [`window`] at a time, and hands the results to `consume` in the order the
/// items came. Nothing waits: the task that finishes the next result in order hands it (and
/// any after it that are ready) on and takes new items. The first error in item order
/// (from `produce`, `work` or `consume`) is returned, as a loop over the items would.
/// Not `parallel`: that loop, on the calling thread.
fn in_order<T: Send, U: Send>(
    parallel: bool,
    mut produce: impl FnMut() -> Option<Result<T>> + Send,
    work: impl Fn(T) -> Result<U> + Sync,
    mut consume: impl FnMut(U) -> UnitResult + Send,
) -> UnitResult {
    if !parallel {
        while let Some(item) = produce() {
            consume(work(item?)?)?;
        }
        return Ok(());
    }
    let window = window();
    let line = Mutex::new(Line {
        produce,
        consume,
        taken: 0,
        ended: false,
        given: 0,
        ready: BTreeMap::new(),
        failed: None,
    });
    rayon::scope(|s| {
        fn refill<'s, T: Send + 's, U: Send + 's, P, C>(
            line: &'s Mutex<Line<P, C, U>>,
            l: &mut Line<P, C, U>,
            s: &rayon::Scope<'s>,
            work: &'s (impl Fn(T) -> Result<U> + Sync),
            window: usize,
        ) where
            P: FnMut() -> Option<Result<T>> + Send,
            C: FnMut(U) -> UnitResult + Send,
        {
            while !l.ended && l.failed.is_none() && l.taken - l.given < window {
                let i = l.taken;
                match (l.produce)() {
                    None => l.ended = true,
                    Some(Err(e)) => {
                        // an item that could not be taken fails in its place
                        l.ready.insert(i, Err(e));
                        l.taken += 1;
                        l.ended = true;
                    }
                    Some(Ok(item)) => {
                        l.taken += 1;
                        s.spawn(move |s| {
                            let result = work(item);
                            let mut l = line.lock().unwrap_or_else(|e| e.into_inner());
                            l.ready.insert(i, result);
                            give(&mut l);
                            refill(line, &mut l, s, work, window);
                        });
                    }
                }
            }
            give(l);
        }
        fn give<P, C, U>(l: &mut Line<P, C, U>)
        where
            C: FnMut(U) -> UnitResult,
        {
            while l.failed.is_none() {
                let Some(result) = l.ready.remove(&l.given) else {
                    break;
                };
                l.given += 1;
                if let Err(e) = result.and_then(&mut l.consume) {
                    l.failed = Some(e);
                }
            }
        }
        let mut l = line.lock().unwrap_or_else(|e| e.into_inner());
        refill(&line, &mut l, s, &work, window);
    });
    let l = line.into_inner().unwrap_or_else(|e| e.into_inner());
    l.failed.map_or(Ok(()), Err)
}

#[cfg(test)]
mod tests {
    use super::*;
    use exr::prelude::{
        AnyChannel, AnyChannels, Blocks, Compression, Encoding, FlatSamples, Layer,
        LayerAttributes, LineOrder, ReadLayers, SmallVec, Vec2, WritableImage,
    };
    use std::io::Cursor;

    /// Decoded as the exr crate's own reader does it.
    fn exr_decode(bytes: &[u8]) -> Result<FlatImage> {
        exr::prelude::read()
            .no_deep_data()
            .largest_resolution_level()
            .all_channels()
            .all_layers()
            .all_attributes()
            .pedantic()
            .from_buffered(Cursor::new(bytes))
    }

    fn exr_read(bytes: &[u8]) -> FlatImage {
        exr_decode(bytes).unwrap()
    }

    fn exr_write(image: &FlatImage, parallel: bool) -> Vec<u8> {
        let mut out = Cursor::new(Vec::new());
        let w = image.write();
        if parallel { w } else { w.non_parallel() }
            .to_buffered(&mut out)
            .unwrap();
        out.into_inner()
    }

    fn ours(image: &FlatImage) -> Vec<u8> {
        let mut out = Cursor::new(Vec::new());
        encode(image, None, None, &mut out).unwrap();
        out.into_inner()
    }

    /// With the headers' attributes in name order (the exr crate keeps custom attributes in
    /// a hash map, so two writes of one image can differ there).
    fn canonical(mut bytes: Vec<u8>) -> Vec<u8> {
        super::super::exr::canonicalize_header_bytes(&mut bytes);
        bytes
    }

    /// A layer of half R, G, B and float A (values with a few repeats, so that each
    /// compression has something to do), and a second one of float Z, in two parts.
    fn two_parts(w: usize, h: usize, encoding: Encoding) -> FlatImage {
        let value = |c: usize, i: usize| ((i * 7 + c * 13) % 61) as f32 * 0.37 - 3.0;
        let half = |c: usize| {
            FlatSamples::F16(
                (0..w * h)
                    .map(|i| exr::prelude::f16::from_f32(value(c, i)))
                    .collect(),
            )
        };
        let float = |c: usize| FlatSamples::F32((0..w * h).map(|i| value(c, i / 3)).collect());
        let mut beauty: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
        for (c, name) in ["R", "G", "B"].into_iter().enumerate() {
            beauty.push(AnyChannel::new(name, half(c)));
        }
        beauty.push(AnyChannel::new("A", float(3)));
        let mut depth: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
        depth.push(AnyChannel::new("Z", float(4)));
        let layer = |name: &str, channels| {
            Layer::new(
                (w, h),
                LayerAttributes::named(name),
                encoding,
                AnyChannels::sort(channels),
            )
        };
        let layers: SmallVec<[_; 2]> =
            SmallVec::from_vec(vec![layer("beauty", beauty), layer("depth", depth)]);
        exr::prelude::Image::from_layers(
            exr::meta::header::ImageAttributes::with_size((w, h)),
            layers,
        )
    }

    fn encodings() -> Vec<Encoding> {
        let mut all = Vec::new();
        for compression in [
            Compression::Uncompressed,
            Compression::RLE,
            Compression::ZIP1,
            Compression::ZIP16,
            Compression::PIZ,
            Compression::PXR24,
            Compression::B44,
            Compression::B44A,
        ] {
            for blocks in [Blocks::ScanLines, Blocks::Tiles(Vec2(16, 8))] {
                for line_order in [LineOrder::Increasing, LineOrder::Decreasing] {
                    all.push(Encoding {
                        compression,
                        blocks,
                        line_order,
                    });
                }
            }
        }
        all
    }

    fn pool(threads: usize) -> rayon::ThreadPool {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
    }

    fn fail(what: String) -> exr::error::Error {
        exr::error::Error::Invalid(what.into())
    }

    /// Runs `in_order` over 0..n with work of uneven length, failing where told; also says
    /// how many items were at most taken and not yet handed on.
    fn run(
        threads: usize,
        n: usize,
        produce_fails: Option<usize>,
        work_fails: Option<usize>,
        consume_fails: Option<usize>,
    ) -> (Vec<usize>, UnitResult, usize) {
        use std::sync::atomic::{AtomicUsize, Ordering};
        let (out, most) = (AtomicUsize::new(0), AtomicUsize::new(0));
        let mut given = Vec::new();
        let mut next = 0;
        let result = pool(threads).install(|| {
            in_order(
                true,
                || {
                    let i = next;
                    next += 1;
                    match i {
                        _ if i == n => None,
                        _ if Some(i) == produce_fails => Some(Err(fail(format!("take {i}")))),
                        _ => {
                            let now = out.fetch_add(1, Ordering::SeqCst) + 1;
                            most.fetch_max(now, Ordering::SeqCst);
                            Some(Ok(i))
                        }
                    }
                },
                |i| {
                    std::thread::sleep(std::time::Duration::from_micros((i * 37 % 11) as u64 * 50));
                    if Some(i) == work_fails {
                        Err(fail(format!("work {i}")))
                    } else {
                        Ok(i)
                    }
                },
                |i| {
                    if Some(i) == consume_fails {
                        return Err(fail(format!("give {i}")));
                    }
                    given.push(i);
                    out.fetch_sub(1, Ordering::SeqCst);
                    Ok(())
                },
            )
        });
        (given, result, most.into_inner())
    }

    #[test]
    fn in_order_keeps_the_order_and_the_window() {
        for threads in [1, 2, 3, 8] {
            let (given, result, most) = run(threads, 300, None, None, None);
            assert!(result.is_ok());
            assert_eq!(given, (0..300).collect::<Vec<_>>(), "{threads} threads");
            // the first items fill the window at once
            assert_eq!(most, threads + 2, "taken at once on {threads} threads");
            let (given, result, _) = run(threads, 0, None, None, None);
            assert!(result.is_ok() && given.is_empty());
        }
    }

    #[test]
    fn in_order_fails_with_the_first_error_in_item_order() {
        for threads in [1, 2, 3] {
            let cases = [
                ((Some(50), Some(30), None), "work 30", 30),
                ((Some(30), Some(50), None), "take 30", 30),
                ((Some(90), None, Some(20)), "give 20", 20),
                ((None, Some(7), Some(8)), "work 7", 7),
                ((Some(0), None, None), "take 0", 0),
            ];
            for ((take, work, give), want, before) in cases {
                let (given, result, _) = run(threads, 100, take, work, give);
                let err = result.expect_err(want).to_string();
                assert!(err.contains(want), "{err}, not {want}");
                assert_eq!(given, (0..before).collect::<Vec<_>>(), "{want}");
            }
        }
    }

    fn is_zip(encoding: &Encoding) -> bool {
        matches!(encoding.compression, Compression::ZIP1 | Compression::ZIP16)
    }

    #[test]
    fn reads_and_writes_as_the_exr_crate_on_any_pool() {
        for encoding in encodings() {
            // 37 x 45: partial blocks and tiles at the right and bottom edges
            let image = two_parts(37, 45, encoding);
            let file = exr_write(&image, false);
            let want = exr_read(&file);
            let written = pool(1).install(|| ours(&want));
            for threads in [1, 2, 3] {
                pool(threads).install(|| {
                    let got = decode(Cursor::new(&file)).unwrap();
                    assert!(
                        got == want,
                        "{encoding:?} on {threads} threads: decoded differs"
                    );
                    assert!(
                        ours(&want) == written,
                        "{encoding:?} on {threads} threads: bytes differ from 1 thread's"
                    );
                });
            }
            // ZIP is compressed by libdeflate (src/io/zip.rs): other bytes, the same image
            // to the exr crate's reader; every other compression is the exr crate's own
            assert!(
                exr_read(&written) == want,
                "{encoding:?}: read back differs"
            );
            assert_eq!(written == file, !is_zip(&encoding), "{encoding:?}");
            if encoding.line_order == LineOrder::Increasing {
                assert!(exr_write(&image, true) == file, "{encoding:?}");
            }
        }
    }

    /// Planes for the channels of `layer` named in `names`, with values beyond half's range,
    /// infinities and NaN among them; and `file` with those channels filled from them as
    /// the samples they are stored as, the way they were written before [`Given`].
    fn given_and_filled<'a>(
        file: &FlatImage,
        layer: usize,
        names: &[&str],
        planes: &'a mut Vec<Vec<f32>>,
    ) -> (FlatImage, FlatImage, Given<'a>) {
        let (mut empty, mut filled) = (file.clone(), file.clone());
        let list = &file.layer_data[layer].channel_data.list;
        let odd = [
            70000.0,
            -1e9,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            -0.0,
        ];
        let mut types = Vec::new();
        for (ci, c) in list.iter().enumerate() {
            if !names.iter().any(|n| c.name.eq(n)) {
                types.push(None);
                continue;
            }
            let mut plane: Vec<f32> = match &c.sample_data {
                FlatSamples::F16(v) => v.iter().map(|h| h.to_f32()).collect(),
                FlatSamples::F32(v) => v.clone(),
                FlatSamples::U32(_) => unreachable!(),
            };
            let n = plane.len();
            for (i, o) in odd.iter().enumerate() {
                plane[(i * 29 + ci * 5) % n] = *o;
            }
            let (ty, stored, none) = match c.sample_data {
                FlatSamples::F16(_) => (
                    SampleType::F16,
                    FlatSamples::F16(plane.iter().map(|&v| to_half(v)).collect()),
                    FlatSamples::F16(Vec::new()),
                ),
                _ => (
                    SampleType::F32,
                    FlatSamples::F32(plane.clone()),
                    FlatSamples::F32(Vec::new()),
                ),
            };
            filled.layer_data[layer].channel_data.list[ci].sample_data = stored;
            empty.layer_data[layer].channel_data.list[ci].sample_data = none;
            planes.push(plane);
            types.push(Some(ty));
        }
        let mut planes = planes.iter();
        let planes = types
            .into_iter()
            .map(|t| t.map(|ty| (planes.next().unwrap().as_slice(), ty)))
            .collect();
        (empty, filled, Given { layer, planes })
    }

    #[test]
    fn given_planes_write_what_the_filled_file_writes() {
        // half R, G, B and float A in the first part, float Z in the second, partial blocks
        for encoding in encodings() {
            let file = two_parts(37, 45, encoding);
            for (layer, names) in [
                (0, &["R", "G", "B", "A"][..]),
                (0, &["G", "B"][..]),
                (1, &["Z"][..]),
            ] {
                let mut planes = Vec::new();
                let (empty, filled, given) = given_and_filled(&file, layer, names, &mut planes);
                let mut out = Cursor::new(Vec::new());
                pool(2)
                    .install(|| encode(&empty, Some(&given), None, &mut out))
                    .unwrap();
                assert!(
                    canonical(out.into_inner()) == canonical(ours(&filled)),
                    "{encoding:?}, part {layer}, {names:?}"
                );
            }
        }
    }

    #[test]
    fn zip_blocks_that_would_grow_are_stored_raw() {
        // random bits do not compress: each block must be stored as it is, not larger
        let (w, h) = (64, 40);
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        let mut noise = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            f32::from_bits((x as u32 & 0x3fff_ffff) | 0x3000_0000)
        };
        let mut list: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
        list.push(AnyChannel::new(
            "Y",
            FlatSamples::F32((0..w * h).map(|_| noise()).collect()),
        ));
        let layer = Layer::new(
            (w, h),
            LayerAttributes::default(),
            Encoding::SMALL_LOSSLESS,
            AnyChannels::sort(list),
        );
        let zip = exr::prelude::Image::from_layers(
            exr::meta::header::ImageAttributes::with_size((w, h)),
            SmallVec::from_vec(vec![layer]),
        );
        let file = exr_write(&zip, false);
        let image = exr_read(&file);
        let written = ours(&image);
        assert!(exr_read(&written) == image);
        // the exr crate stores these blocks raw too: the same length, 4 bytes a pixel
        assert_eq!(written.len(), file.len());
        assert!(written.len() < w * h * 4 + 1000, "{}", written.len());
    }

    #[test]
    fn a_real_render_comes_back_the_same() {
        // Blender's multilayer EXR: every render pass of the view layer, half and float
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/fixtures/room/room_0008spp.exr"
        );
        let bytes = std::fs::read(path).unwrap();
        let want = exr_read(&bytes);
        let written = canonical(pool(1).install(|| ours(&want)));
        assert!(exr_read(&written) == want, "read back differs");
        for threads in [1, 2] {
            pool(threads).install(|| {
                let got = decode(Cursor::new(&bytes)).unwrap();
                assert!(got == want, "decoded differs on {threads} threads");
                assert!(canonical(ours(&got)) == written, "on {threads} threads");
            });
        }
    }

    #[test]
    fn damaged_blocks_fail_as_in_the_exr_crate() {
        let image = two_parts(64, 64, Encoding::SMALL_LOSSLESS);
        let mut file = exr_write(&image, false);
        // the pixel data of the last blocks, past the headers and offset tables
        let n = file.len();
        for b in &mut file[n - 400..n - 100] {
            *b = b.wrapping_mul(31).wrapping_add(7);
        }
        let want = exr_decode(&file).expect_err("damaged");
        for threads in [1, 2, 3] {
            let got = pool(threads)
                .install(|| decode(Cursor::new(&file)))
                .expect_err("damaged");
            assert_eq!(got.to_string(), want.to_string(), "on {threads} threads");
        }
    }
}
