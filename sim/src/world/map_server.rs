//! ROS map_server files: a YAML description plus a PGM (P5 or P2) or PNG image, read into
//! a [`World`] and written from one.
//!
//! Reading follows map_server: a pixel's grey value `v` (colour channels averaged) gives
//! `p = (255 - v) / 255` (`p = v / 255` with `negate: 1`); in `trinary` and `scale` mode
//! `p > occupied_thresh` is occupied, `p < free_thresh` is free, anything else unknown; in
//! `raw` mode the value is the occupancy in percent (0 free, 100 occupied, above 100
//! unknown). Rotated maps (`origin` yaw ≠ 0) are rejected. meshslam convention: an occupied
//! pixel whose grey value is exactly [`PIXEL_RUBBLE`] (after `negate`) is rubble, every
//! other occupied pixel a wall; map_server itself sees rubble as occupied.

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};

use super::yaml::{self, Value};
use super::{Cell, World};
use crate::output::map::{FREE_THRESH, OCCUPIED_THRESH, PIXEL_FREE, PIXEL_OCCUPIED, PIXEL_UNKNOWN};

/// Grey value of rubble in the images meshslam writes (p = 0.75: occupied to map_server).
pub const PIXEL_RUBBLE: u8 = 64;

/// Image format of a written map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ImageFormat {
    #[default]
    Png,
    /// Binary PGM (P5).
    Pgm,
}

/// How pixel values become occupancy (map_server's `mode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    Trinary,
    Scale,
    Raw,
}

/// Why a map_server map could not be read or written. Names the file and the key or line.
#[derive(Debug, thiserror::Error)]
pub enum MapServerError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}:{line}: {what}")]
    Yaml {
        path: PathBuf,
        line: usize,
        what: String,
    },
    #[error("{path}: key `{key}`: {what}")]
    Key {
        path: PathBuf,
        key: String,
        what: String,
    },
    #[error("{path}: {what}")]
    Image { path: PathBuf, what: String },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> MapServerError + '_ {
    move |source| MapServerError::Io {
        path: path.to_owned(),
        source,
    }
}

fn image_err(path: &Path, what: impl Into<String>) -> MapServerError {
    MapServerError::Image {
        path: path.to_owned(),
        what: what.into(),
    }
}

/// The YAML's settings after validation.
#[derive(Debug)]
struct Meta {
    image: PathBuf,
    resolution_m: f64,
    origin_m: [f64; 2],
    negate: bool,
    occupied_thresh: f64,
    free_thresh: f64,
    mode: Mode,
}

fn parse_meta(yaml_path: &Path, text: &str) -> Result<Meta, MapServerError> {
    let doc = yaml::parse(text).map_err(|e| MapServerError::Yaml {
        path: yaml_path.to_owned(),
        line: e.line,
        what: e.what,
    })?;
    let key_err = |key: &str, what: String| MapServerError::Key {
        path: yaml_path.to_owned(),
        key: key.to_owned(),
        what,
    };
    let scalar = |key: &str| -> Result<Option<&str>, MapServerError> {
        match doc.get(key) {
            None => Ok(None),
            Some((Value::Scalar(s), _)) => Ok(Some(s.as_str())),
            Some((Value::List(_), line)) => Err(key_err(
                key,
                format!("line {line}: expected a single value, got a sequence"),
            )),
        }
    };
    let number = |key: &str, default: Option<f64>| -> Result<f64, MapServerError> {
        match scalar(key)? {
            None => default.ok_or_else(|| key_err(key, "missing".into())),
            Some(s) => s
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| key_err(key, format!("`{s}` is not a finite number"))),
        }
    };
    let image = scalar("image")?.ok_or_else(|| key_err("image", "missing".into()))?;
    if image.is_empty() {
        return Err(key_err("image", "empty file name".into()));
    }
    let resolution_m = number("resolution", None)?;
    if resolution_m <= 0.0 {
        return Err(key_err(
            "resolution",
            format!("must be > 0, got {resolution_m}"),
        ));
    }
    let origin = match doc.get("origin") {
        None => return Err(key_err("origin", "missing".into())),
        Some((Value::Scalar(s), _)) => {
            return Err(key_err(
                "origin",
                format!("expected [x, y, yaw], got `{s}`"),
            ));
        }
        Some((Value::List(items), _)) => items,
    };
    if origin.len() != 3 {
        return Err(key_err(
            "origin",
            format!("expected 3 numbers [x, y, yaw], got {}", origin.len()),
        ));
    }
    let mut o = [0.0f64; 3];
    for (v, s) in o.iter_mut().zip(origin) {
        *v = s
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| key_err("origin", format!("`{s}` is not a finite number")))?;
    }
    if o[2] != 0.0 {
        return Err(key_err(
            "origin",
            format!("yaw {} is not supported (rotated maps); use 0", o[2]),
        ));
    }
    let negate = match scalar("negate")? {
        None | Some("0" | "false") => false,
        Some("1" | "true") => true,
        Some(s) => return Err(key_err("negate", format!("expected 0 or 1, got `{s}`"))),
    };
    let occupied_thresh = number("occupied_thresh", Some(f64::from(OCCUPIED_THRESH)))?;
    let free_thresh = number("free_thresh", Some(f64::from(FREE_THRESH)))?;
    for (key, v) in [
        ("occupied_thresh", occupied_thresh),
        ("free_thresh", free_thresh),
    ] {
        if !(0.0..=1.0).contains(&v) {
            return Err(key_err(key, format!("must be in [0, 1], got {v}")));
        }
    }
    if free_thresh >= occupied_thresh {
        return Err(key_err(
            "free_thresh",
            format!("{free_thresh} must be below occupied_thresh {occupied_thresh}"),
        ));
    }
    let mode = match scalar("mode")? {
        None | Some("trinary") => Mode::Trinary,
        Some("scale") => Mode::Scale,
        Some("raw") => Mode::Raw,
        Some(s) => {
            return Err(key_err(
                "mode",
                format!("expected trinary, scale or raw, got `{s}`"),
            ));
        }
    };
    let image = Path::new(image);
    let image = if image.is_absolute() {
        image.to_owned()
    } else {
        yaml_path.parent().unwrap_or(Path::new(".")).join(image)
    };
    Ok(Meta {
        image,
        resolution_m,
        origin_m: [o[0], o[1]],
        negate,
        occupied_thresh,
        free_thresh,
        mode,
    })
}

/// A decoded image: grey values scaled to 0..=255 and an optional alpha, rows top first.
struct Grey {
    width: usize,
    height: usize,
    grey: Vec<u8>,
    alpha: Option<Vec<u8>>,
}

/// Reads a map_server map: the YAML at `yaml_path` and the image it names.
///
/// # Errors
/// Unreadable files, YAML outside the map_server subset, missing or invalid keys, and
/// malformed or unsupported images, each naming the file and the key or line.
pub fn read(yaml_path: &Path) -> Result<World, MapServerError> {
    let text = std::fs::read_to_string(yaml_path).map_err(io_err(yaml_path))?;
    let meta = parse_meta(yaml_path, &text)?;
    let img = read_image(&meta.image)?;
    let mut cells = vec![Cell::Unknown; img.width * img.height];
    for row in 0..img.height {
        let y = img.height - 1 - row;
        for x in 0..img.width {
            let i = row * img.width + x;
            let v = img.grey[i];
            let transparent = img.alpha.as_ref().is_some_and(|a| a[i] < 255);
            cells[y * img.width + x] = classify(&meta, v, transparent);
        }
    }
    World::from_cells(
        meta.resolution_m,
        meta.origin_m[0],
        meta.origin_m[1],
        img.width,
        img.height,
        cells,
    )
    .map_err(|e| image_err(&meta.image, e.to_string()))
}

fn classify(meta: &Meta, v: u8, transparent: bool) -> Cell {
    let v = if meta.negate { 255 - v } else { v };
    match meta.mode {
        Mode::Raw => match v {
            0 => Cell::Free,
            100 => Cell::Wall,
            101..=255 => Cell::Unknown,
            p => threshold(meta, f64::from(p) / 100.0, false),
        },
        Mode::Scale if transparent => Cell::Unknown,
        Mode::Trinary | Mode::Scale => {
            let p = f64::from(255 - v) / 255.0;
            threshold(meta, p, v == PIXEL_RUBBLE)
        }
    }
}

fn threshold(meta: &Meta, p: f64, rubble: bool) -> Cell {
    if p > meta.occupied_thresh {
        if rubble { Cell::Rubble } else { Cell::Wall }
    } else if p < meta.free_thresh {
        Cell::Free
    } else {
        Cell::Unknown
    }
}

fn read_image(path: &Path) -> Result<Grey, MapServerError> {
    let file = std::fs::File::open(path).map_err(io_err(path))?;
    let mut reader = BufReader::new(file);
    let head = reader.fill_buf().map_err(io_err(path))?;
    let is_png = head.starts_with(&[0x89, b'P', b'N', b'G']);
    let is_pgm = head.starts_with(b"P5") || head.starts_with(b"P2");
    if is_png {
        read_png(path, reader)
    } else if is_pgm {
        let mut bytes = Vec::new();
        reader.read_to_end(&mut bytes).map_err(io_err(path))?;
        read_pgm(path, &bytes)
    } else {
        Err(image_err(path, "not a PNG or a PGM (P5/P2) image"))
    }
}

fn read_png(path: &Path, reader: BufReader<std::fs::File>) -> Result<Grey, MapServerError> {
    let mut decoder = png::Decoder::new(reader);
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder
        .read_info()
        .map_err(|e| image_err(path, format!("PNG: {e}")))?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| image_err(path, "PNG too large"))?;
    let mut buf = vec![0; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| image_err(path, format!("PNG: {e}")))?;
    let (width, height) = (info.width as usize, info.height as usize);
    let (channels, has_alpha) = match info.color_type {
        png::ColorType::Grayscale => (1, false),
        png::ColorType::GrayscaleAlpha => (2, true),
        png::ColorType::Rgb => (3, false),
        png::ColorType::Rgba => (4, true),
        png::ColorType::Indexed => return Err(image_err(path, "PNG: palette not expanded")),
    };
    let colours = if has_alpha { channels - 1 } else { channels };
    let line = info.line_size;
    let mut grey = Vec::with_capacity(width * height);
    let mut alpha = has_alpha.then(|| Vec::with_capacity(width * height));
    for row in 0..height {
        let bytes = &buf[row * line..row * line + width * channels];
        for px in bytes.chunks_exact(channels) {
            let sum: u32 = px[..colours].iter().map(|&c| u32::from(c)).sum();
            grey.push((sum / colours as u32) as u8);
            if let Some(a) = alpha.as_mut() {
                a.push(px[channels - 1]);
            }
        }
    }
    Ok(Grey {
        width,
        height,
        grey,
        alpha,
    })
}

/// Parses a PGM: magic, width, height, maxval (with `#` comments between), then the
/// pixels (binary for P5, 8 or 16 bit big-endian; decimal for P2).
fn read_pgm(path: &Path, bytes: &[u8]) -> Result<Grey, MapServerError> {
    let mut pos = 2;
    let mut header = [0usize; 3];
    for (n, name) in header.iter_mut().zip(["width", "height", "maxval"]) {
        *n = pgm_number(bytes, &mut pos)
            .ok_or_else(|| image_err(path, format!("PGM header: missing or bad {name}")))?;
    }
    let [width, height, maxval] = header;
    if width == 0 || height == 0 {
        return Err(image_err(
            path,
            format!("PGM: empty image {width} x {height}"),
        ));
    }
    if !(1..=65535).contains(&maxval) {
        return Err(image_err(
            path,
            format!("PGM: maxval {maxval} not in 1..=65535"),
        ));
    }
    let count = width
        .checked_mul(height)
        .ok_or_else(|| image_err(path, "PGM: image too large"))?;
    let scale = |v: usize| -> u8 { ((v.min(maxval) * 255 + maxval / 2) / maxval) as u8 };
    // Never allocate by the header's word: every pixel takes at least one byte of the file
    // (P2: a digit and a separator), so the file's length bounds the pixel count.
    let mut grey = Vec::with_capacity(count.min(bytes.len()));
    if bytes.starts_with(b"P5") {
        // Exactly one whitespace byte separates maxval from the pixels.
        pos += 1;
        let bpp = if maxval > 255 { 2 } else { 1 };
        let data = bytes.get(pos..).unwrap_or_default();
        if count.checked_mul(bpp).is_none_or(|need| data.len() < need) {
            return Err(image_err(
                path,
                format!(
                    "PGM: truncated: {width} x {height} needs {} bytes of pixels, found {}",
                    count.saturating_mul(bpp),
                    data.len()
                ),
            ));
        }
        for px in data[..count * bpp].chunks_exact(bpp) {
            let v = if bpp == 2 {
                (usize::from(px[0]) << 8) | usize::from(px[1])
            } else {
                usize::from(px[0])
            };
            grey.push(scale(v));
        }
    } else {
        for k in 0..count {
            let v = pgm_number(bytes, &mut pos).ok_or_else(|| {
                image_err(
                    path,
                    format!("P2: pixel {k} of {count} missing or not a number"),
                )
            })?;
            grey.push(scale(v));
        }
    }
    Ok(Grey {
        width,
        height,
        grey,
        alpha: None,
    })
}

/// The next decimal number in a PGM header or P2 body, skipping whitespace and comments.
fn pgm_number(bytes: &[u8], pos: &mut usize) -> Option<usize> {
    loop {
        match bytes.get(*pos)? {
            b'#' => {
                while *bytes.get(*pos)? != b'\n' {
                    *pos += 1;
                }
            }
            b if b.is_ascii_whitespace() => *pos += 1,
            _ => break,
        }
    }
    let start = *pos;
    while bytes.get(*pos).is_some_and(u8::is_ascii_digit) {
        *pos += 1;
    }
    std::str::from_utf8(&bytes[start..*pos]).ok()?.parse().ok()
}

/// Grey value of a cell in the images meshslam writes.
#[must_use]
pub fn pixel_of(cell: Cell) -> u8 {
    match cell {
        Cell::Free => PIXEL_FREE,
        Cell::Wall => PIXEL_OCCUPIED,
        Cell::Rubble => PIXEL_RUBBLE,
        Cell::Unknown => PIXEL_UNKNOWN,
    }
}

/// The world's pixels, rows top to bottom.
fn image_rows(world: &World) -> Vec<u8> {
    let (w, h) = (world.width(), world.height());
    let mut out = Vec::with_capacity(w * h);
    for row in world.cells().chunks_exact(w).rev() {
        out.extend(row.iter().map(|&c| pixel_of(c)));
    }
    out
}

/// The YAML text for a world whose image is `image_name`.
#[must_use]
pub fn yaml_text(world: &World, image_name: &str) -> String {
    let [ox, oy] = world.origin_m();
    format!(
        "image: {image_name}\nmode: trinary\nresolution: {}\norigin: [{ox:?}, {oy:?}, 0.0]\nnegate: 0\noccupied_thresh: {OCCUPIED_THRESH}\nfree_thresh: {FREE_THRESH}\n",
        world.resolution_m()
    )
}

/// Writes `<stem>.yaml` and `<stem>.png` (or `.pgm`) into `dir`; returns the YAML's path.
///
/// # Errors
/// When a file cannot be written.
pub fn write(
    dir: &Path,
    stem: &str,
    world: &World,
    format: ImageFormat,
) -> Result<PathBuf, MapServerError> {
    let image_name = match format {
        ImageFormat::Png => format!("{stem}.png"),
        ImageFormat::Pgm => format!("{stem}.pgm"),
    };
    let image_path = dir.join(&image_name);
    let rows = image_rows(world);
    match format {
        ImageFormat::Pgm => {
            let mut bytes = format!("P5\n{} {}\n255\n", world.width(), world.height()).into_bytes();
            bytes.extend(rows);
            std::fs::write(&image_path, bytes).map_err(io_err(&image_path))?;
        }
        ImageFormat::Png => write_png(&image_path, world.width(), world.height(), &rows)?,
    }
    let yaml_path = dir.join(format!("{stem}.yaml"));
    std::fs::write(&yaml_path, yaml_text(world, &image_name)).map_err(io_err(&yaml_path))?;
    Ok(yaml_path)
}

fn write_png(path: &Path, width: usize, height: usize, rows: &[u8]) -> Result<(), MapServerError> {
    let (Ok(w), Ok(h)) = (u32::try_from(width), u32::try_from(height)) else {
        return Err(image_err(path, "map too large for PNG"));
    };
    let file = std::fs::File::create(path).map_err(io_err(path))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Eight);
    let png_err = |e: png::EncodingError| image_err(path, format!("PNG: {e}"));
    let mut writer = enc.write_header().map_err(png_err)?;
    writer.write_image_data(rows).map_err(png_err)?;
    writer.finish().map_err(png_err)
}
