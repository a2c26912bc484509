//! The global map as the console holds it: square tiles of occupancy cells, replaced one by
//! one as the master publishes changed tiles, and its exports (ROS map_server PGM + YAML,
//! PNG) with the same conventions as the simulator's (`sim/src/output/map.rs`): free 254,
//! occupied 0, unknown 205, `occupied_thresh` 0.65, `free_thresh` 0.196, row 0 of the
//! image at the top, `origin` the lower-left corner of the lower-left cell.

use std::collections::BTreeMap;

use serde::Serialize;

/// Probability above which a cell is drawn occupied (map_server's `occupied_thresh`).
pub const OCCUPIED_THRESH: f32 = 0.65;
/// Probability below which a cell is drawn free (map_server's `free_thresh`).
pub const FREE_THRESH: f32 = 0.196;
pub const PIXEL_FREE: u8 = 254;
pub const PIXEL_OCCUPIED: u8 = 0;
pub const PIXEL_UNKNOWN: u8 = 205;
/// Cell value meaning "unknown" (others are occupancy percent, 0..=100).
pub const CELL_UNKNOWN: u8 = 255;
/// Tiles kept (bounded against a flood of forged tile keys): 4096 tiles of 64 x 64 cells
/// at 5 cm is 13 km², far more than a building.
const MAX_TILES: usize = 4096;
/// Exports larger than this many cells are refused (a forged far-away tile would
/// otherwise make a huge image).
pub const MAX_EXPORT_CELLS: usize = 64 * 1024 * 1024;

/// The map_server pixel of one cell.
pub fn pixel(cell: u8) -> u8 {
    if cell == CELL_UNKNOWN || cell > 100 {
        return PIXEL_UNKNOWN;
    }
    let p = f32::from(cell) / 100.0;
    if p > OCCUPIED_THRESH {
        PIXEL_OCCUPIED
    } else if p < FREE_THRESH {
        PIXEL_FREE
    } else {
        PIXEL_UNKNOWN
    }
}

#[derive(Debug, Clone)]
struct Tile {
    /// `side * side` cells, row-major, row 0 at the smallest y.
    cells: Vec<u8>,
    resolution_m: f64,
    changed_rev: u64,
    /// The tile as the browser draws it ([`tile_png`]), base64, made once per tile.
    png_b64: String,
    /// Cells drawn free and cells known (free, occupied or in between), counted once.
    free_cells: usize,
    known_cells: usize,
}

/// Known area of the map (tiles of the current version's resolution).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct KnownArea {
    /// Cells drawn free (below [`FREE_THRESH`]), m².
    pub free_m2: f64,
    /// Every known cell, m².
    pub known_m2: f64,
}

/// Geometry and identity of the global map.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MapHeader {
    pub version: u64,
    pub digest_hex: String,
    pub resolution_m: f64,
    /// Map-frame coordinates of the lower-left corner of cell (0, 0) of tile (0, 0).
    pub origin_x_m: f64,
    pub origin_y_m: f64,
    /// Cells per tile side.
    pub tile_side: usize,
    pub submap_count: u32,
    pub constraint_count: u32,
    /// The tiles (`[tx, ty]`) this version is made of; the browser drops any other.
    pub tiles: Vec<[i32; 2]>,
}

/// One tile for the browser: a PNG ([`tile_png`]), base64.
#[derive(Debug, Clone, Serialize)]
pub struct TileView {
    pub tx: i32,
    pub ty: i32,
    pub png_b64: String,
}

/// The browser's colours (dark theme): free cells dark grey, occupied light grey, unknown
/// transparent, in palette order free, occupied, unknown.
const TILE_PALETTE_RGB: [u8; 9] = [40, 40, 40, 230, 230, 230, 0, 0, 0];
const TILE_PALETTE_ALPHA: [u8; 3] = [255, 255, 0];

/// A tile as a 2-bit indexed PNG (palette [`TILE_PALETTE_RGB`], unknown transparent), top
/// row first: a 64 x 64 tile is 4 kB of cells but typically 100-600 bytes of PNG, which the
/// browser decodes natively. Raw pixels in base64 (5.5 kB a tile) were most of a map
/// update on a thin link.
pub fn tile_png(cells: &[u8], side: usize) -> Result<Vec<u8>, String> {
    let side_u32 = u32::try_from(side).map_err(|_| format!("tile side {side}"))?;
    let row_bytes = side.div_ceil(4);
    let mut packed = vec![0u8; row_bytes * side];
    for (out_row, row) in (0..side).rev().enumerate() {
        for (col, &cell) in cells[row * side..(row + 1) * side].iter().enumerate() {
            let index = match pixel(cell) {
                PIXEL_FREE => 0u8,
                PIXEL_OCCUPIED => 1,
                _ => 2,
            };
            packed[out_row * row_bytes + col / 4] |= index << (6 - 2 * (col % 4));
        }
    }
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, side_u32, side_u32);
        enc.set_color(png::ColorType::Indexed);
        enc.set_depth(png::BitDepth::Two);
        enc.set_palette(&TILE_PALETTE_RGB[..]);
        enc.set_trns(&TILE_PALETTE_ALPHA[..]);
        enc.set_compression(png::Compression::High);
        let mut writer = enc.write_header().map_err(|e| e.to_string())?;
        writer
            .write_image_data(&packed)
            .map_err(|e| e.to_string())?;
        writer.finish().map_err(|e| e.to_string())?;
    }
    Ok(out)
}

/// The tiled global map.
#[derive(Debug, Clone)]
pub struct GlobalMap {
    side: usize,
    header: Option<MapHeader>,
    header_rev: u64,
    tiles: BTreeMap<(i32, i32), Tile>,
}

/// A rendered map image.
#[derive(Debug, Clone, PartialEq)]
pub struct Raster {
    pub resolution_m: f64,
    pub origin_x_m: f64,
    pub origin_y_m: f64,
    pub width: usize,
    pub height: usize,
    /// map_server pixels, row 0 at the top.
    pub pixels: Vec<u8>,
}

const B64: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

/// Standard base64 with padding (RFC 4648).
pub fn base64(bytes: &[u8]) -> String {
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            chunk.get(1).copied().unwrap_or(0),
            chunk.get(2).copied().unwrap_or(0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for (i, shift) in [18u32, 12, 6, 0].into_iter().enumerate() {
            if i <= chunk.len() {
                out.push(char::from(B64[((n >> shift) & 63) as usize]));
            } else {
                out.push('=');
            }
        }
    }
    out
}

impl GlobalMap {
    /// An empty map of `side` x `side`-cell tiles.
    pub fn new(side: usize) -> Self {
        Self {
            side,
            header: None,
            header_rev: 0,
            tiles: BTreeMap::new(),
        }
    }

    pub fn header(&self) -> Option<&MapHeader> {
        self.header.as_ref()
    }

    pub fn tile_count(&self) -> usize {
        self.tiles.len()
    }

    /// A new version of the map: tiles at another resolution, and tiles the new version
    /// does not list, are dropped. Tiles that came before the first summary are marked
    /// changed so browsers get them now.
    pub fn set_header(&mut self, header: MapHeader, rev: u64) {
        let resolution_m = header.resolution_m;
        let keep: std::collections::BTreeSet<(i32, i32)> =
            header.tiles.iter().map(|t| (t[0], t[1])).collect();
        self.tiles
            .retain(|k, t| t.resolution_m == resolution_m && keep.contains(k));
        if self.header.is_none() {
            for t in self.tiles.values_mut() {
                t.changed_rev = rev;
            }
        }
        if self.header.as_ref() != Some(&header) {
            self.header = Some(header);
            self.header_rev = rev;
        }
    }

    /// Whether tile (`tx`, `ty`) is held with exactly these cells at this resolution.
    pub fn holds(&self, tx: i32, ty: i32, resolution_m: f64, cells: &[u8]) -> bool {
        self.tiles
            .get(&(tx, ty))
            .is_some_and(|t| t.resolution_m == resolution_m && t.cells == cells)
    }

    /// Replaces tile (`tx`, `ty`) with `cells` (`side²` values, row 0 at the smallest y).
    /// A tile may come before its version's summary. Errors say why a tile was refused.
    pub fn set_tile(
        &mut self,
        tx: i32,
        ty: i32,
        resolution_m: f64,
        cells: Vec<u8>,
        rev: u64,
    ) -> Result<(), String> {
        if cells.len() != self.side * self.side {
            return Err(format!(
                "tile ({tx}, {ty}) has {} cells, not {}",
                cells.len(),
                self.side * self.side
            ));
        }
        if !self.tiles.contains_key(&(tx, ty)) && self.tiles.len() >= MAX_TILES {
            return Err(format!("more than {MAX_TILES} tiles"));
        }
        let free_cells = cells.iter().filter(|&&c| pixel(c) == PIXEL_FREE).count();
        let known_cells = cells.iter().filter(|&&c| c <= 100).count();
        let png_b64 = base64(&tile_png(&cells, self.side)?);
        self.tiles.insert(
            (tx, ty),
            Tile {
                cells,
                resolution_m,
                changed_rev: rev,
                png_b64,
                free_cells,
                known_cells,
            },
        );
        Ok(())
    }

    /// Known free and known area over the tiles of the current version.
    pub fn known_area(&self) -> KnownArea {
        let Some(h) = &self.header else {
            return KnownArea::default();
        };
        let cell_m2 = h.resolution_m * h.resolution_m;
        let (free, known) = self
            .tiles
            .values()
            .filter(|t| t.resolution_m == h.resolution_m)
            .fold((0usize, 0usize), |(f, k), t| {
                (f + t.free_cells, k + t.known_cells)
            });
        KnownArea {
            free_m2: free as f64 * cell_m2,
            known_m2: known as f64 * cell_m2,
        }
    }

    /// Drops a tile that the map no longer has.
    pub fn remove_tile(&mut self, tx: i32, ty: i32) {
        self.tiles.remove(&(tx, ty));
    }

    /// Whether the header changed after `rev`.
    pub fn header_changed_since(&self, rev: u64) -> bool {
        self.header_rev > rev
    }

    /// Tiles changed after `rev`, as browser views.
    pub fn tiles_since(&self, rev: u64) -> Vec<TileView> {
        let Some(h) = &self.header else {
            return Vec::new();
        };
        self.tiles
            .iter()
            .filter(|(_, t)| t.changed_rev > rev && t.resolution_m == h.resolution_m)
            .map(|(&(tx, ty), t)| TileView {
                tx,
                ty,
                png_b64: t.png_b64.clone(),
            })
            .collect()
    }

    /// The whole map as one image over the bounding box of its tiles (`None`: no map or
    /// no tile yet). Errors when it would be unreasonably large.
    pub fn raster(&self) -> Result<Option<Raster>, String> {
        let Some(h) = &self.header else {
            return Ok(None);
        };
        let tiles: Vec<(&(i32, i32), &Tile)> = self
            .tiles
            .iter()
            .filter(|(_, t)| t.resolution_m == h.resolution_m)
            .collect();
        let Some((first, _)) = tiles.first() else {
            return Ok(None);
        };
        let (mut tx0, mut ty0, mut tx1, mut ty1) = (first.0, first.1, first.0, first.1);
        for &(&(tx, ty), _) in &tiles {
            tx0 = tx0.min(tx);
            ty0 = ty0.min(ty);
            tx1 = tx1.max(tx);
            ty1 = ty1.max(ty);
        }
        let side = self.side;
        let tiles_x =
            usize::try_from(i64::from(tx1) - i64::from(tx0) + 1).map_err(|e| e.to_string())?;
        let tiles_y =
            usize::try_from(i64::from(ty1) - i64::from(ty0) + 1).map_err(|e| e.to_string())?;
        let (width, height) = (tiles_x * side, tiles_y * side);
        if width.saturating_mul(height) > MAX_EXPORT_CELLS {
            return Err(format!(
                "the map spans {width} x {height} cells, more than an export allows"
            ));
        }
        let mut pixels = vec![PIXEL_UNKNOWN; width * height];
        for &(&(tx, ty), tile) in &tiles {
            let col0 = (tx - tx0) as usize * side;
            let row0 = (ty - ty0) as usize * side; // from the bottom
            for r in 0..side {
                let image_row = height - 1 - (row0 + r);
                let dst = image_row * width + col0;
                for (c, &cell) in tile.cells[r * side..(r + 1) * side].iter().enumerate() {
                    pixels[dst + c] = pixel(cell);
                }
            }
        }
        Ok(Some(Raster {
            resolution_m: h.resolution_m,
            origin_x_m: h.origin_x_m + f64::from(tx0) * side as f64 * h.resolution_m,
            origin_y_m: h.origin_y_m + f64::from(ty0) * side as f64 * h.resolution_m,
            width,
            height,
            pixels,
        }))
    }
}

impl Raster {
    /// Binary PGM (P5).
    pub fn pgm(&self) -> Vec<u8> {
        let mut bytes = format!(
            "P5\n# meshslam global map, {} m/cell\n{} {}\n255\n",
            self.resolution_m, self.width, self.height
        )
        .into_bytes();
        bytes.extend_from_slice(&self.pixels);
        bytes
    }

    /// The map_server YAML naming `image`.
    pub fn yaml(&self, image: &str) -> String {
        format!(
            "image: {image}\nresolution: {}\norigin: [{}, {}, 0.0]\nnegate: 0\noccupied_thresh: {OCCUPIED_THRESH}\nfree_thresh: {FREE_THRESH}\n",
            self.resolution_m, self.origin_x_m, self.origin_y_m
        )
    }

    /// 8-bit greyscale PNG with the PGM's pixels.
    pub fn png(&self) -> Result<Vec<u8>, String> {
        let (Ok(w), Ok(h)) = (u32::try_from(self.width), u32::try_from(self.height)) else {
            return Err("map too large for PNG".to_owned());
        };
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, w, h);
            enc.set_color(png::ColorType::Grayscale);
            enc.set_depth(png::BitDepth::Eight);
            let mut writer = enc.write_header().map_err(|e| e.to_string())?;
            writer
                .write_image_data(&self.pixels)
                .map_err(|e| e.to_string())?;
            writer.finish().map_err(|e| e.to_string())?;
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn header() -> MapHeader {
        MapHeader {
            version: 3,
            digest_hex: "ab".repeat(32),
            resolution_m: 0.5,
            origin_x_m: -1.0,
            origin_y_m: -2.0,
            tile_side: 2,
            submap_count: 4,
            constraint_count: 1,
            tiles: vec![[0, 0], [1, 1], [5, 5]],
        }
    }

    #[test]
    fn a_tile_png_decodes_to_its_cells_top_row_first_and_is_small() {
        let side = 64;
        // Unknown everywhere, a free room, one occupied wall row at y = 10, and one cell
        // in between the thresholds (drawn unknown, as map_server does).
        let mut cells = vec![CELL_UNKNOWN; side * side];
        for y in 5..40 {
            for x in 3..50 {
                cells[y * side + x] = 5;
            }
        }
        for x in 0..side {
            cells[10 * side + x] = 90;
        }
        cells[20 * side + 20] = 40;
        let png_bytes = tile_png(&cells, side).unwrap();
        assert!(png_bytes.len() < 400, "{} bytes", png_bytes.len());
        let mut decoder = png::Decoder::new(std::io::Cursor::new(png_bytes));
        decoder.set_transformations(png::Transformations::EXPAND);
        let mut reader = decoder.read_info().unwrap();
        let mut rgba = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut rgba).unwrap();
        assert_eq!((info.width, info.height), (64, 64));
        assert_eq!(info.color_type, png::ColorType::Rgba);
        for y in 0..side {
            for x in 0..side {
                // Image row 0 is the top: the largest y.
                let px = &rgba[4 * ((side - 1 - y) * side + x)..][..4];
                let want: [u8; 4] = match pixel(cells[y * side + x]) {
                    PIXEL_FREE => [40, 40, 40, 255],
                    PIXEL_OCCUPIED => [230, 230, 230, 255],
                    _ => [0, 0, 0, 0],
                };
                assert_eq!(px, want, "cell ({x}, {y})");
            }
        }
    }

    #[test]
    fn base64_matches_rfc_4648_vectors() {
        for (input, want) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(input.as_bytes()), want);
        }
    }

    #[test]
    fn tiles_make_one_map_server_image_with_rows_flipped() {
        let mut m = GlobalMap::new(2);
        // Tile (0,0): bottom row occupied, free; top row unknown, 50 %. Before the summary.
        m.set_tile(0, 0, 0.5, vec![90, 10, CELL_UNKNOWN, 50], 1)
            .unwrap();
        assert_eq!(m.raster().unwrap(), None, "no summary yet");
        m.set_header(header(), 2);
        // Tile (1,1): all free.
        m.set_tile(1, 1, 0.5, vec![0; 4], 3).unwrap();
        assert!(
            m.set_tile(2, 2, 0.5, vec![0; 3], 4).is_err(),
            "wrong cell count"
        );
        let r = m.raster().unwrap().unwrap();
        assert_eq!((r.width, r.height), (4, 4));
        assert_eq!((r.origin_x_m, r.origin_y_m), (-1.0, -2.0));
        #[rustfmt::skip]
        let want = vec![
            205, 205, 254, 254,
            205, 205, 254, 254,
            205, 205, 205, 205,
            0, 254, 205, 205,
        ];
        assert_eq!(r.pixels, want);
        let pgm = r.pgm();
        assert!(pgm.starts_with(b"P5\n"));
        assert!(pgm.ends_with(&want));
        let yaml = r.yaml("map.pgm");
        assert!(yaml.contains("image: map.pgm\n") && yaml.contains("origin: [-1, -2, 0.0]"));
        assert!(r.png().unwrap().starts_with(&[0x89, b'P', b'N', b'G']));
        // Only tiles changed after a revision go to the browser.
        let changed = m.tiles_since(2);
        assert_eq!(changed.len(), 1);
        assert_eq!((changed[0].tx, changed[0].ty), (1, 1));
        let early = m.tiles_since(1);
        assert_eq!(
            early.len(),
            2,
            "the tile from before the summary is sent with it"
        );
        // A version that no longer lists (1, 1) drops it; a new resolution drops the rest.
        m.set_header(
            MapHeader {
                version: 4,
                tiles: vec![[0, 0]],
                ..header()
            },
            5,
        );
        assert_eq!(m.tile_count(), 1);
        m.set_header(
            MapHeader {
                resolution_m: 0.25,
                ..header()
            },
            6,
        );
        assert_eq!(m.tile_count(), 0);
    }
}
