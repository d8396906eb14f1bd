//! OpenEXR via the `exr` crate, used directly so that nothing is dropped: every layer,
//! channel and attribute of the input is kept, and only the beauty channels change.
//!
//! The beauty is the first layer with `R`, `G`, `B` channels (plus `A` when present), or
//! else the first with a `Y` channel (gray). Its samples may be half or float. Writing an
//! image that came from an EXR keeps each beauty channel's sample type (half stays half),
//! the layer's compression and everything else in the file. An EXR made from a PNG is one
//! float layer with lossless ZIP compression (16 lines a block).

use super::{atomic, check_size, Decoded, Source};
use crate::error::{Error, Result};
use crate::image::{Image, Transfer};
use exr::prelude::{
    f16, AnyChannel, AnyChannels, Blocks, Compression, Encoding, FlatSamples, Image as ExrImage,
    Layer, LayerAttributes, LineOrder, ReadChannels, ReadLayers, SmallVec, WritableImage,
};
use std::path::Path;

type FlatImage = exr::image::FlatImage;

/// Sample precision of one channel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SampleType {
    F16,
    F32,
}

/// An EXR input with its beauty planes taken out; what the writer needs to put it back.
#[derive(Clone, Debug)]
pub struct ExrSource {
    file: FlatImage,
    layer: usize,
    /// Indices into the layer's channel list: colour channels in R, G, B (or Y) order.
    color: Vec<usize>,
    alpha: Option<usize>,
    types: Vec<SampleType>,
}

impl ExrSource {
    /// Sample type of each beauty channel: colour first, then alpha.
    pub fn sample_types(&self) -> &[SampleType] {
        &self.types
    }

    /// Compression of the beauty layer.
    pub fn compression(&self) -> Compression {
        self.file.layer_data[self.layer].encoding.compression
    }
}

fn exr_err(e: exr::error::Error) -> Error {
    match e {
        exr::error::Error::Io(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
            Error::Decode("the file is truncated".into())
        }
        exr::error::Error::Io(io) => Error::Io(io),
        exr::error::Error::NotSupported(m) => Error::Unsupported(format!("OpenEXR feature: {m}")),
        exr::error::Error::Invalid(m) => Error::Decode(format!("invalid OpenEXR file: {m}")),
        exr::error::Error::Aborted => Error::Interrupted,
    }
}

/// Reads an EXR file.
pub fn read(path: &Path, max_pixels: u64) -> Result<Decoded> {
    let meta = exr::meta::MetaData::read_from_file(path, false).map_err(exr_err)?;
    let mut total: u64 = 0;
    for h in meta.headers.iter() {
        if h.deep {
            return Err(Error::Unsupported("deep OpenEXR data".into()));
        }
        check_size(h.layer_size.0, h.layer_size.1, max_pixels)?;
        total += h.layer_size.0 as u64 * h.layer_size.1 as u64;
    }
    if total > max_pixels {
        let h = &meta.headers[0];
        return Err(Error::TooLarge {
            width: h.layer_size.0,
            height: h.layer_size.1,
            pixels: total,
            limit: max_pixels,
        });
    }
    let file: FlatImage = exr::prelude::read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .all_layers()
        .all_attributes()
        .pedantic()
        .from_file(path)
        .map_err(exr_err)?;
    from_flat(file)
}

fn find_beauty(file: &FlatImage) -> Option<(usize, Vec<usize>, Option<usize>)> {
    let index = |layer: &Layer<AnyChannels<FlatSamples>>, name: &str| {
        layer.channel_data.list.iter().position(|c| c.name.eq(name))
    };
    for (li, layer) in file.layer_data.iter().enumerate() {
        if let (Some(r), Some(g), Some(b)) =
            (index(layer, "R"), index(layer, "G"), index(layer, "B"))
        {
            return Some((li, vec![r, g, b], index(layer, "A")));
        }
    }
    for (li, layer) in file.layer_data.iter().enumerate() {
        if let Some(y) = index(layer, "Y") {
            return Some((li, vec![y], index(layer, "A")));
        }
    }
    None
}

/// Takes the beauty planes out of a decoded EXR.
fn from_flat(mut file: FlatImage) -> Result<Decoded> {
    let (layer, color, alpha) = find_beauty(&file)
        .ok_or_else(|| Error::Unsupported("no layer with R, G, B or Y channels".into()))?;
    let l = &mut file.layer_data[layer];
    let (w, h) = (l.size.0, l.size.1);
    let mut types = Vec::new();
    let mut take = |ci: usize| -> Result<Vec<f32>> {
        let ch = &mut l.channel_data.list[ci];
        if ch.sampling != exr::math::Vec2(1, 1) {
            return Err(Error::Unsupported(format!(
                "subsampled channel {}",
                ch.name
            )));
        }
        let data = std::mem::replace(&mut ch.sample_data, FlatSamples::F32(Vec::new()));
        match data {
            FlatSamples::F16(v) => {
                types.push(SampleType::F16);
                Ok(v.iter().map(|s| s.to_f32()).collect())
            }
            FlatSamples::F32(v) => {
                types.push(SampleType::F32);
                Ok(v)
            }
            FlatSamples::U32(_) => Err(Error::Unsupported(format!(
                "32-bit integer colour channel {}",
                ch.name
            ))),
        }
    };
    let planes = color.iter().map(|&c| take(c)).collect::<Result<Vec<_>>>()?;
    let alpha_plane = alpha.map(&mut take).transpose()?;
    let image = Image::new(w, h, planes, alpha_plane, Transfer::Linear)?;
    Ok(Decoded {
        image,
        source: Source::Exr(Box::new(ExrSource {
            file,
            layer,
            color,
            alpha,
            types,
        })),
    })
}

fn samples(plane: &[f32], ty: SampleType) -> FlatSamples {
    match ty {
        SampleType::F16 => FlatSamples::F16(plane.iter().map(|&v| f16::from_f32(v)).collect()),
        SampleType::F32 => FlatSamples::F32(plane.to_vec()),
    }
}

/// Writes `image` as EXR: into the structure of `source` when the input was an EXR,
/// else as a new single-layer float file.
pub fn write(path: &Path, image: &Image, source: Option<&ExrSource>) -> Result<()> {
    let img = image.to_transfer(Transfer::Linear);
    let file = match source {
        Some(src) => {
            let mut file = src.file.clone();
            let layer = &mut file.layer_data[src.layer];
            if layer.size.0 != img.width
                || layer.size.1 != img.height
                || src.color.len() != img.color.len()
            {
                return Err(Error::InvalidParameter(
                    "the image no longer matches its EXR source".into(),
                ));
            }
            let mut types = src.types.iter();
            for (&ci, plane) in src.color.iter().zip(&img.color) {
                layer.channel_data.list[ci].sample_data =
                    samples(plane, *types.next().expect("one type per channel"));
            }
            if let (Some(ai), Some(a)) = (src.alpha, &img.alpha) {
                layer.channel_data.list[ai].sample_data =
                    samples(a, *types.next().expect("one type per channel"));
            }
            file
        }
        None => new_file(&img),
    };
    atomic::write_with(path, |out| file.write().to_buffered(out).map_err(exr_err))
}

fn new_file(img: &Image) -> FlatImage {
    let names: &[&str] = if img.color.len() == 3 {
        &["R", "G", "B"]
    } else {
        &["Y"]
    };
    let mut list: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
    for (name, plane) in names.iter().zip(&img.color) {
        list.push(AnyChannel::new(*name, FlatSamples::F32(plane.clone())));
    }
    if let Some(a) = &img.alpha {
        list.push(AnyChannel::new("A", FlatSamples::F32(a.clone())));
    }
    let encoding = Encoding {
        compression: Compression::ZIP16,
        blocks: Blocks::ScanLines,
        line_order: LineOrder::Increasing,
    };
    let layer = Layer::new(
        (img.width, img.height),
        LayerAttributes::default(),
        encoding,
        AnyChannels::sort(list),
    );
    let single = ExrImage::from_layer(layer);
    let mut layers: exr::image::Layers<AnyChannels<FlatSamples>> = SmallVec::new();
    layers.push(single.layer_data);
    ExrImage::from_layers(single.attributes, layers)
}
