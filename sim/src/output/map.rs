//! Map images: ROS map_server PGM + YAML (free 254, occupied 0, unknown 205) and PNG.

use std::io::Write;
use std::path::Path;

use super::OutputError;

/// Probability above which a cell is drawn occupied (map_server's `occupied_thresh`).
pub const OCCUPIED_THRESH: f32 = 0.65;
/// Probability below which a cell is drawn free (map_server's `free_thresh`).
pub const FREE_THRESH: f32 = 0.196;

pub const PIXEL_FREE: u8 = 254;
pub const PIXEL_OCCUPIED: u8 = 0;
pub const PIXEL_UNKNOWN: u8 = 205;

/// A rendered occupancy map, independent of the engine's grid type.
#[derive(Debug, Clone, PartialEq)]
pub struct MapRaster {
    pub resolution_m: f64,
    /// World coordinates of the lower-left corner of cell (0, 0) — map_server's `origin`.
    pub origin_x_m: f64,
    pub origin_y_m: f64,
    pub width: usize,
    pub height: usize,
    /// Occupancy probability per cell, row-major with row 0 at the *bottom* (smallest y);
    /// `None` = unknown.
    pub probability: Vec<Option<f32>>,
}

impl MapRaster {
    /// Pixel value of the cell at column `x`, row `y` (row 0 at the bottom).
    #[must_use]
    pub fn pixel(&self, x: usize, y: usize) -> u8 {
        match self.probability.get(y * self.width + x).copied().flatten() {
            Some(p) if p > OCCUPIED_THRESH => PIXEL_OCCUPIED,
            Some(p) if p < FREE_THRESH => PIXEL_FREE,
            _ => PIXEL_UNKNOWN,
        }
    }

    /// Image rows top to bottom (as PGM and PNG store them).
    #[must_use]
    pub fn image_rows(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.width * self.height);
        for row in (0..self.height).rev() {
            for col in 0..self.width {
                out.push(self.pixel(col, row));
            }
        }
        out
    }
}

/// Writes `<stem>.pgm` (binary P5) and `<stem>.yaml` into `dir`.
///
/// # Errors
/// When a file cannot be written.
pub fn write_map_server(dir: &Path, stem: &str, map: &MapRaster) -> Result<(), OutputError> {
    let pgm_name = format!("{stem}.pgm");
    let pgm = dir.join(&pgm_name);
    let mut bytes = format!(
        "P5\n# meshslam occupancy map, {} m/cell\n{} {}\n255\n",
        map.resolution_m, map.width, map.height
    )
    .into_bytes();
    bytes.extend(map.image_rows());
    std::fs::write(&pgm, bytes).map_err(|e| OutputError::io(&pgm, &e))?;

    let yaml = dir.join(format!("{stem}.yaml"));
    let text = format!(
        "image: {pgm_name}\nresolution: {}\norigin: [{}, {}, 0.0]\nnegate: 0\noccupied_thresh: {OCCUPIED_THRESH}\nfree_thresh: {FREE_THRESH}\n",
        map.resolution_m, map.origin_x_m, map.origin_y_m
    );
    let mut f = std::fs::File::create(&yaml).map_err(|e| OutputError::io(&yaml, &e))?;
    f.write_all(text.as_bytes())
        .map_err(|e| OutputError::io(&yaml, &e))
}

/// Writes an 8-bit greyscale PNG with the same pixels as the PGM.
///
/// # Errors
/// When the file cannot be written or the map is empty.
pub fn write_png(path: &Path, map: &MapRaster) -> Result<(), OutputError> {
    let (Ok(w), Ok(h)) = (u32::try_from(map.width), u32::try_from(map.height)) else {
        return Err(OutputError {
            path: path.to_owned(),
            what: "map too large for PNG".to_owned(),
        });
    };
    if w == 0 || h == 0 {
        return Err(OutputError {
            path: path.to_owned(),
            what: "empty map".to_owned(),
        });
    }
    let file = std::fs::File::create(path).map_err(|e| OutputError::io(path, &e))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().map_err(|e| OutputError::io(path, &e))?;
    writer
        .write_image_data(&map.image_rows())
        .map_err(|e| OutputError::io(path, &e))?;
    writer.finish().map_err(|e| OutputError::io(path, &e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixels_follow_map_server_conventions_and_rows_flip() {
        let map = MapRaster {
            resolution_m: 0.05,
            origin_x_m: -1.0,
            origin_y_m: -2.0,
            width: 3,
            height: 2,
            // bottom row: occupied, free, unknown; top row: unknown(0.5), None, free
            probability: vec![Some(0.9), Some(0.1), Some(0.5), Some(0.5), None, Some(0.0)],
        };
        assert_eq!(map.image_rows(), vec![205, 205, 254, 0, 254, 205]);
        let dir = tempfile::tempdir().unwrap();
        write_map_server(dir.path(), "map", &map).unwrap();
        let pgm = std::fs::read(dir.path().join("map.pgm")).unwrap();
        assert!(pgm.starts_with(b"P5\n"));
        assert!(pgm.ends_with(&[205, 205, 254, 0, 254, 205]));
        let yaml = std::fs::read_to_string(dir.path().join("map.yaml")).unwrap();
        assert!(yaml.contains("image: map.pgm\n"));
        assert!(yaml.contains("origin: [-1, -2, 0.0]"));
        assert!(yaml.contains("free_thresh: 0.196"));
        write_png(&dir.path().join("map.png"), &map).unwrap();
        let png = std::fs::read(dir.path().join("map.png")).unwrap();
        assert!(png.starts_with(&[0x89, b'P', b'N', b'G']));
    }
}
