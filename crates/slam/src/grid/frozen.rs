//! The compact form of a finished (immutable) grid: what a finished sub-map keeps.
//!
//! A live tile holds 4 KiB of `f32` log-odds and, once a scan endpoint fell into it,
//! 12 KiB of per-cell endpoint means. A finished sub-map's log-odds take few distinct
//! values (sums of the insertion model's increments, clamped), so a frozen grid keeps one
//! palette of the exact `f32` values (by bits, most frequent first) and per tile 1-byte
//! (or, past 256 values, 2-byte) indices into it; the endpoint means only for the cells
//! that have any (a 1024-bit mask and the `[x, y, weight]` sums of those cells). Every
//! read (`log_odds`, `hit_mean_m`, `for_each_known`, `bounds`) returns exactly what the
//! live grid returned, bit for bit, so matching, rendering and hashing a frozen grid give
//! the same results; [`OccupancyGrid::thaw`] gives back the live tiles unchanged.
//!
//! A write to a frozen grid thaws it first (finished sub-maps are never written; the
//! grid stays correct if one is).

use super::{
    CellBounds, CellIndex, OccupancyGrid, TILE_BITS, TILE_CELLS, TILE_MASK, TILE_SIDE, Tile,
};
use std::sync::Arc;

/// No tile at this slot.
const NO_TILE: u32 = u32::MAX;
/// Most palette entries (2-byte indices).
const MAX_PALETTE: usize = 1 << 16;

/// The frozen tiles of a grid (see the module docs).
#[derive(Debug, PartialEq)]
pub(super) struct Frozen {
    /// Tile coordinates of `slots[0]`; `slots` covers exactly the allocated tiles' box.
    origin_tile_x: i32,
    origin_tile_y: i32,
    width_tiles: i32,
    height_tiles: i32,
    /// Row-major, index into `tiles` or [`NO_TILE`].
    slots: Vec<u32>,
    /// Distinct log-odds values, most frequent first (ties by bits).
    palette: Vec<f32>,
    /// In row-major tile order.
    tiles: Vec<FrozenTile>,
}

#[derive(Debug, PartialEq)]
struct FrozenTile {
    cells: Cells,
    means: Option<Box<SparseMeans>>,
}

/// A tile's log-odds: palette indices, or (values beyond the palette) the values.
#[derive(Debug, PartialEq)]
enum Cells {
    U8(Box<[u8; TILE_CELLS]>),
    U16(Box<[u16; TILE_CELLS]>),
    F32(Box<[f32; TILE_CELLS]>),
}

/// Endpoint sums of the cells that have any: bit `i` of `mask` set for cell `i`; its sums
/// are `values[rank]`, rank = set bits before it (`base[word]` + the word's lower bits).
#[derive(Debug, PartialEq)]
struct SparseMeans {
    mask: [u64; TILE_CELLS / 64],
    base: [u16; TILE_CELLS / 64],
    values: Box<[[f32; 3]]>,
}

impl SparseMeans {
    fn from_dense(dense: &[[f32; 3]; TILE_CELLS]) -> Self {
        let mut mask = [0u64; TILE_CELLS / 64];
        let mut base = [0u16; TILE_CELLS / 64];
        let mut values = Vec::new();
        for (w, word) in mask.iter_mut().enumerate() {
            base[w] = values.len() as u16;
            for b in 0..64 {
                let m = dense[w * 64 + b];
                if m.iter().any(|v| v.to_bits() != 0) {
                    *word |= 1 << b;
                    values.push(m);
                }
            }
        }
        Self {
            mask,
            base,
            values: values.into_boxed_slice(),
        }
    }

    #[inline]
    fn get(&self, offset: usize) -> Option<[f32; 3]> {
        let (w, b) = (offset >> 6, offset & 63);
        let word = self.mask[w];
        if (word >> b) & 1 == 0 {
            return None;
        }
        let rank = usize::from(self.base[w]) + (word & ((1u64 << b) - 1)).count_ones() as usize;
        self.values.get(rank).copied()
    }

    fn to_dense(&self) -> Box<[[f32; 3]; TILE_CELLS]> {
        let mut dense = Box::new([[0.0f32; 3]; TILE_CELLS]);
        for (i, m) in dense.iter_mut().enumerate() {
            if let Some(v) = self.get(i) {
                *m = v;
            }
        }
        dense
    }

    fn heap_bytes(&self) -> usize {
        std::mem::size_of::<Self>() + std::mem::size_of_val(&*self.values)
    }
}

impl FrozenTile {
    #[inline]
    fn log_odds(&self, palette: &[f32], offset: usize) -> f32 {
        match &self.cells {
            Cells::U8(c) => palette[usize::from(c[offset])],
            Cells::U16(c) => palette[usize::from(c[offset])],
            Cells::F32(c) => c[offset],
        }
    }

    fn heap_bytes(&self) -> usize {
        let cells = match &self.cells {
            Cells::U8(_) => std::mem::size_of::<[u8; TILE_CELLS]>(),
            Cells::U16(_) => std::mem::size_of::<[u16; TILE_CELLS]>(),
            Cells::F32(_) => std::mem::size_of::<[f32; TILE_CELLS]>(),
        };
        std::mem::size_of::<Self>() + cells + self.means.as_ref().map_or(0, |m| m.heap_bytes())
    }

    /// Address of the tile's cells (its identity for memory accounting).
    fn id(&self) -> usize {
        match &self.cells {
            Cells::U8(c) => c.as_ptr() as usize,
            Cells::U16(c) => c.as_ptr() as usize,
            Cells::F32(c) => c.as_ptr() as usize,
        }
    }

    fn thaw(&self, palette: &[f32]) -> Tile {
        let mut log_odds = [0.0f32; TILE_CELLS];
        for (i, l) in log_odds.iter_mut().enumerate() {
            *l = self.log_odds(palette, i);
        }
        Tile {
            log_odds,
            hit_mean: self.means.as_ref().map(|m| m.to_dense()),
        }
    }
}

impl Frozen {
    /// Freezes the allocated tiles of a live tile array (row-major, `width × height`
    /// tiles from `(origin_x, origin_y)`).
    fn from_tiles(
        tiles: &[Option<Arc<Tile>>],
        origin_x: i32,
        origin_y: i32,
        width: i32,
        height: i32,
    ) -> Self {
        // Box of the allocated tiles, and every cell's value (by bits).
        let (mut x0, mut y0, mut x1, mut y1) = (i32::MAX, i32::MAX, i32::MIN, i32::MIN);
        let mut all: Vec<u32> = Vec::new();
        for ty in 0..height {
            for tx in 0..width {
                let Some(t) = &tiles[(ty * width + tx) as usize] else {
                    continue;
                };
                x0 = x0.min(tx);
                y0 = y0.min(ty);
                x1 = x1.max(tx);
                y1 = y1.max(ty);
                all.extend(t.log_odds.iter().map(|l| l.to_bits()));
            }
        }
        if x0 > x1 {
            return Self {
                origin_tile_x: 0,
                origin_tile_y: 0,
                width_tiles: 0,
                height_tiles: 0,
                slots: Vec::new(),
                palette: Vec::new(),
                tiles: Vec::new(),
            };
        }
        all.sort_unstable();
        let mut by_count: Vec<(usize, u32)> = all
            .chunk_by(|a, b| a == b)
            .map(|run| (run.len(), run[0]))
            .collect();
        drop(all);
        by_count.sort_unstable_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
        by_count.truncate(MAX_PALETTE);
        // (bits, palette index), sorted by bits for lookup.
        let mut index: Vec<(u32, u16)> = by_count
            .iter()
            .enumerate()
            .map(|(i, &(_, bits))| (bits, i as u16))
            .collect();
        index.sort_unstable();
        let palette: Vec<f32> = by_count.iter().map(|&(_, b)| f32::from_bits(b)).collect();
        let (w, h) = (x1 - x0 + 1, y1 - y0 + 1);
        let mut slots = vec![NO_TILE; (w * h) as usize];
        let mut frozen_tiles = Vec::new();
        for ty in y0..=y1 {
            for tx in x0..=x1 {
                let Some(t) = &tiles[(ty * width + tx) as usize] else {
                    continue;
                };
                slots[((ty - y0) * w + (tx - x0)) as usize] = frozen_tiles.len() as u32;
                frozen_tiles.push(FrozenTile {
                    cells: pack(&t.log_odds, &index),
                    means: t
                        .hit_mean
                        .as_ref()
                        .map(|m| Box::new(SparseMeans::from_dense(m))),
                });
            }
        }
        Self {
            origin_tile_x: origin_x + x0,
            origin_tile_y: origin_y + y0,
            width_tiles: w,
            height_tiles: h,
            slots,
            palette,
            tiles: frozen_tiles,
        }
    }

    #[inline]
    fn tile_at(&self, tile_x: i32, tile_y: i32) -> Option<&FrozenTile> {
        let tx = tile_x - self.origin_tile_x;
        let ty = tile_y - self.origin_tile_y;
        if tx < 0 || ty < 0 || tx >= self.width_tiles || ty >= self.height_tiles {
            return None;
        }
        let slot = self.slots[(ty * self.width_tiles + tx) as usize];
        self.tiles.get(slot as usize)
    }

    #[inline]
    pub(super) fn log_odds(&self, cell: CellIndex) -> f32 {
        match self.tile_at(cell.x >> TILE_BITS, cell.y >> TILE_BITS) {
            Some(t) => t.log_odds(&self.palette, super::cell_offset(cell)),
            None => 0.0,
        }
    }

    /// [`Self::log_odds`] as a call: keeps the live grid's hot `log_odds` small.
    #[inline(never)]
    pub(super) fn log_odds_outlined(&self, cell: CellIndex) -> f32 {
        self.log_odds(cell)
    }

    /// The endpoint sums `[x, y, weight]` of a cell and its log-odds.
    #[inline]
    pub(super) fn hit_sums(&self, cell: CellIndex) -> Option<([f32; 3], f32)> {
        let t = self.tile_at(cell.x >> TILE_BITS, cell.y >> TILE_BITS)?;
        let i = super::cell_offset(cell);
        let m = t.means.as_ref()?.get(i).unwrap_or([0.0; 3]);
        Some((m, t.log_odds(&self.palette, i)))
    }

    pub(super) fn bounds(&self) -> CellBounds {
        CellBounds::of_tiles(self.slots_in_order().map(|(tx, ty, _)| (tx, ty)))
    }

    /// Calls `f(tile_x, tile_y, tile)` for every tile, row-major.
    fn for_each_slot(&self, mut f: impl FnMut(i32, i32, &FrozenTile)) {
        for (tx, ty, t) in self.slots_in_order() {
            f(tx, ty, t);
        }
    }

    /// `(tile_x, tile_y, tile)` of every tile, row-major.
    fn slots_in_order(&self) -> impl Iterator<Item = (i32, i32, &FrozenTile)> {
        (0..self.height_tiles).flat_map(move |ty| {
            (0..self.width_tiles).filter_map(move |tx| {
                let slot = self.slots[(ty * self.width_tiles + tx) as usize];
                self.tiles
                    .get(slot as usize)
                    .map(|t| (self.origin_tile_x + tx, self.origin_tile_y + ty, t))
            })
        })
    }

    pub(super) fn for_each_known(&self, mut f: impl FnMut(CellIndex, f32)) {
        self.for_each_slot(|tx, ty, t| {
            let (bx, by) = (tx * TILE_SIDE, ty * TILE_SIDE);
            for i in 0..TILE_CELLS {
                let l = t.log_odds(&self.palette, i);
                if l != 0.0 {
                    let i = i as i32;
                    f(
                        CellIndex::new(bx + (i & TILE_MASK), by + (i >> TILE_BITS)),
                        l,
                    );
                }
            }
        });
    }

    pub(super) fn num_tiles(&self) -> usize {
        self.tiles.len()
    }

    pub(super) fn tile_ids(&self) -> Vec<usize> {
        self.tiles.iter().map(FrozenTile::id).collect()
    }

    pub(super) fn for_each_tile(&self, mut f: impl FnMut(usize, usize)) {
        for t in &self.tiles {
            f(t.id(), t.heap_bytes());
        }
    }

    pub(super) fn tiles_bytes(&self) -> usize {
        self.tiles.iter().map(FrozenTile::heap_bytes).sum()
    }

    /// The slot array, the palette and the tile list.
    pub(super) fn array_bytes(&self) -> usize {
        std::mem::size_of::<Self>()
            + self.slots.capacity() * std::mem::size_of::<u32>()
            + self.palette.capacity() * std::mem::size_of::<f32>()
            + self.tiles.capacity() * std::mem::size_of::<FrozenTile>()
    }
}

fn pack(values: &[f32; TILE_CELLS], index: &[(u32, u16)]) -> Cells {
    let mut idx = [0u16; TILE_CELLS];
    // Neighbouring cells mostly hold the same value: look up only on a change.
    let mut last: Option<(u32, u16)> = None;
    for (i, l) in values.iter().enumerate() {
        let bits = l.to_bits();
        let k = match last {
            Some((b, k)) if b == bits => k,
            _ => match index.binary_search_by_key(&bits, |e| e.0) {
                Ok(at) => index[at].1,
                Err(_) => return Cells::F32(Box::new(*values)),
            },
        };
        last = Some((bits, k));
        idx[i] = k;
    }
    if idx.iter().all(|&k| k <= u16::from(u8::MAX)) {
        let mut small = Box::new([0u8; TILE_CELLS]);
        for (s, &k) in small.iter_mut().zip(&idx) {
            *s = k as u8;
        }
        Cells::U8(small)
    } else {
        Cells::U16(Box::new(idx))
    }
}

impl OccupancyGrid {
    /// Turns the grid into its compact, read-only form (see the module docs): every read
    /// returns what it returned before. Idempotent. For finished sub-maps.
    pub fn freeze(&mut self) {
        if self.frozen.is_some() {
            return;
        }
        let frozen = Frozen::from_tiles(
            &self.tiles,
            self.origin_tile_x,
            self.origin_tile_y,
            self.width_tiles,
            self.height_tiles,
        );
        self.tiles = Vec::new();
        self.origin_tile_x = 0;
        self.origin_tile_y = 0;
        self.width_tiles = 0;
        self.height_tiles = 0;
        self.frozen = Some(Arc::new(frozen));
    }

    /// True when the grid is in its compact, read-only form ([`Self::freeze`]).
    #[must_use]
    pub fn is_frozen(&self) -> bool {
        self.frozen.is_some()
    }

    /// Back to live tiles, exactly as they were before [`Self::freeze`] (a no-op on a live
    /// grid). Writes do this themselves.
    #[inline]
    pub fn thaw(&mut self) {
        if self.frozen.is_some() {
            self.thaw_tiles();
        }
    }

    #[cold]
    fn thaw_tiles(&mut self) {
        let Some(frozen) = self.frozen.take() else {
            return;
        };
        let f = &*frozen;
        self.origin_tile_x = f.origin_tile_x;
        self.origin_tile_y = f.origin_tile_y;
        self.width_tiles = f.width_tiles;
        self.height_tiles = f.height_tiles;
        self.tiles = f
            .slots
            .iter()
            .map(|&s| {
                f.tiles
                    .get(s as usize)
                    .map(|t| Arc::new(t.thaw(&f.palette)))
            })
            .collect();
    }

    /// Palette entries of a frozen grid (0 when live). For tests and benchmarks.
    #[must_use]
    pub fn frozen_palette_len(&self) -> usize {
        self.frozen.as_ref().map_or(0, |f| f.palette.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::InsertionModel;
    use crate::pose::Pose2;
    use crate::scan::RangeScan;

    /// A grid with free space, walls with endpoint means, an all-unknown tile and values
    /// from several insertions.
    fn scanned_grid() -> OccupancyGrid {
        let mut g = OccupancyGrid::with_max_extent(0.05, 1024);
        let hits: Vec<[f32; 2]> = (0..180)
            .map(|i| {
                let a = f64::from(i) * std::f64::consts::TAU / 180.0;
                let r = 3.0 + 0.7 * (3.0 * a).sin();
                [(r * a.cos()) as f32, (r * a.sin()) as f32]
            })
            .collect();
        let scan = RangeScan {
            stamp_ns: 0,
            robot_from_laser: Pose2::IDENTITY,
            hits_robot_m: hits,
            misses_robot_m: vec![[0.0, 5.5]],
        };
        for k in 0..12 {
            let pose = Pose2::new(
                0.03 * f64::from(k),
                -0.02 * f64::from(k),
                0.01 * f64::from(k),
            );
            g.insert_scan(&pose, &scan, &InsertionModel::default());
        }
        // A tile allocated with endpoint sums in a free cell (log-odds <= 0).
        g.update_log_odds(CellIndex::new(300, 300), -0.4, -2.0, 2.0);
        g.add_hit_point(300.5 * 0.05, 300.5 * 0.05);
        g
    }

    fn same_reads(a: &OccupancyGrid, b: &OccupancyGrid) {
        assert_eq!(a.bounds(), b.bounds());
        assert_eq!(a.num_tiles(), b.num_tiles());
        let mut ka = Vec::new();
        a.for_each_known(|c, l| ka.push((c, l.to_bits())));
        let mut kb = Vec::new();
        b.for_each_known(|c, l| kb.push((c, l.to_bits())));
        assert_eq!(ka, kb);
        let bd = a.bounds();
        for y in bd.min.y - 3..=bd.max.y + 3 {
            for x in bd.min.x - 3..=bd.max.x + 3 {
                let c = CellIndex::new(x, y);
                assert_eq!(a.log_odds(c).to_bits(), b.log_odds(c).to_bits(), "{c:?}");
                let (ma, mb) = (a.hit_mean_m(c), b.hit_mean_m(c));
                assert_eq!(
                    ma.map(|m| (m.0.to_bits(), m.1.to_bits())),
                    mb.map(|m| (m.0.to_bits(), m.1.to_bits())),
                    "{c:?}"
                );
            }
        }
    }

    #[test]
    fn frozen_reads_equal_the_live_grid_bit_for_bit() {
        let live = scanned_grid();
        let mut frozen = live.clone();
        frozen.freeze();
        assert!(frozen.is_frozen());
        let mut means = 0;
        live.for_each_known(|c, _| means += usize::from(live.hit_mean_m(c).is_some()));
        assert!(means > 100, "{means} cells with endpoint means");
        same_reads(&live, &frozen);
        assert!(
            frozen.heap_bytes() * 4 < live.heap_bytes(),
            "{} vs {}",
            frozen.heap_bytes(),
            live.heap_bytes()
        );
    }

    #[test]
    fn thaw_gives_back_the_live_tiles() {
        let live = scanned_grid();
        let mut g = live.clone();
        g.freeze();
        g.freeze();
        g.thaw();
        assert!(!g.is_frozen());
        same_reads(&live, &g);
        // Tile for tile, endpoint sums of free cells included.
        for ty in -20..20 {
            for tx in -20..20 {
                let a = live.tile_at(tx, ty).map(|t| &**t);
                let b = g.tile_at(tx, ty).map(|t| &**t);
                assert_eq!(a, b, "tile {tx},{ty}");
            }
        }
    }

    #[test]
    fn a_write_to_a_frozen_grid_thaws_it_first() {
        let mut live = scanned_grid();
        let mut g = live.clone();
        g.freeze();
        let c = CellIndex::new(5, -7);
        live.update_log_odds(c, 0.3, -2.0, 2.0);
        g.update_log_odds(c, 0.3, -2.0, 2.0);
        live.add_hit_point(0.26, -0.34);
        g.add_hit_point(0.26, -0.34);
        assert!(!g.is_frozen());
        same_reads(&live, &g);
    }

    #[test]
    fn many_distinct_values_stay_exact() {
        // More than 256 distinct values: 2-byte indices; more than the palette holds:
        // tiles of f32 values.
        for n in [3000, 70_000] {
            let mut g = OccupancyGrid::new(0.05);
            for i in 0..n {
                let c = CellIndex::new(i % 300, i / 300);
                g.update_log_odds(c, 1e-4 * (i as f32 + 1.0), -10.0, 10.0);
            }
            let mut f = g.clone();
            f.freeze();
            assert!(f.frozen_palette_len() > 256);
            assert!(f.frozen_palette_len() <= MAX_PALETTE);
            same_reads(&g, &f);
            let mut t = f.clone();
            t.thaw();
            same_reads(&g, &t);
        }
    }

    #[test]
    fn an_empty_grid_freezes_to_an_empty_grid() {
        let mut g = OccupancyGrid::new(0.05);
        g.freeze();
        assert!(g.bounds().is_empty());
        assert_eq!(g.log_odds(CellIndex::new(0, 0)), 0.0);
        assert_eq!(g.num_tiles(), 0);
        g.thaw();
        assert!(g.bounds().is_empty());
    }
}
