//! Procedural materials: value-noise detail (so image motion is learnable at low resolution),
//! structured patterns (windows, planks, tiles, lane markings), filtered by the pixel footprint
//! to limit aliasing.

/// Linear RGB in `[0, 1]`.
pub type Rgb = [f32; 3];

/// Integer lattice hash to `[0, 1)`.
#[inline]
fn hash3(x: i32, y: i32, z: i32, seed: u32) -> f32 {
    let mut h = (x as u32).wrapping_mul(0x8da6_b343)
        ^ (y as u32).wrapping_mul(0xd816_3841)
        ^ (z as u32).wrapping_mul(0xcb1a_b31f)
        ^ seed.wrapping_mul(0x1656_67b1);
    h ^= h >> 13;
    h = h.wrapping_mul(0x5bd1_e995);
    h ^= h >> 15;
    (h & 0x00ff_ffff) as f32 / 16_777_216.0
}

#[inline]
fn smooth(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

#[inline]
fn lerp(a: f32, b: f32, t: f32) -> f32 {
    a + (b - a) * t
}

/// 3D value noise in `[0, 1)`.
pub fn value_noise3(p: [f32; 3], seed: u32) -> f32 {
    let (fx, fy, fz) = (p[0].floor(), p[1].floor(), p[2].floor());
    let (ix, iy, iz) = (fx as i32, fy as i32, fz as i32);
    let (tx, ty, tz) = (smooth(p[0] - fx), smooth(p[1] - fy), smooth(p[2] - fz));
    let c = |dx, dy, dz| hash3(ix + dx, iy + dy, iz + dz, seed);
    let x00 = lerp(c(0, 0, 0), c(1, 0, 0), tx);
    let x10 = lerp(c(0, 1, 0), c(1, 1, 0), tx);
    let x01 = lerp(c(0, 0, 1), c(1, 0, 1), tx);
    let x11 = lerp(c(0, 1, 1), c(1, 1, 1), tx);
    lerp(lerp(x00, x10, ty), lerp(x01, x11, ty), tz)
}

/// Contrast-stretched fractal noise in `[0, 1]` starting at `base_freq` cycles per metre; octaves finer than the
/// pixel footprint (metres) are replaced by their mean, which keeps distant surfaces from
/// aliasing.
pub fn fbm(p: [f32; 3], base_freq: f32, footprint_m: f32, octaves: u32, seed: u32) -> f32 {
    let mut sum = 0.0;
    let mut norm = 0.0;
    let mut amp = 1.0;
    let mut f = base_freq;
    for k in 0..octaves {
        // Fade an octave out as its wavelength shrinks from two pixels to one.
        let w = (2.0 - f * footprint_m * 2.0).clamp(0.0, 1.0);
        let v = if w > 0.0 {
            value_noise3([p[0] * f, p[1] * f, p[2] * f], seed.wrapping_add(k * 7919))
        } else {
            0.5
        };
        sum += amp * (w * v + (1.0 - w) * 0.5);
        norm += amp;
        amp *= 0.55;
        f *= 2.0;
    }
    // Value-noise octaves average towards 0.5; stretch back to a usable contrast.
    (0.5 + (sum / norm - 0.5) * 2.2).clamp(0.0, 1.0)
}

fn mix(a: Rgb, b: Rgb, t: f32) -> Rgb {
    [
        lerp(a[0], b[0], t),
        lerp(a[1], b[1], t),
        lerp(a[2], b[2], t),
    ]
}

fn scale(a: Rgb, s: f32) -> Rgb {
    [a[0] * s, a[1] * s, a[2] * s]
}

/// Blend weight of a periodic pattern of `period_m` seen with `footprint_m` pixels: 1 when
/// resolved, fading to 0 (the mean colour) when a period shrinks below about two pixels.
fn resolve(period_m: f32, footprint_m: f32) -> f32 {
    ((period_m / footprint_m.max(1e-6) - 2.0) / 2.0).clamp(0.0, 1.0)
}

/// Distance from each ground point to the drive's centreline, rastered in tiles: over the
/// whole drive (the town's placement), or over a window of tiles around the camera (the
/// rendering, [`RoadField::window`]), so what a drive holds while it renders does not grow with
/// its length.
#[derive(Debug, Clone)]
pub struct RoadField {
    /// World xy of cell (0, 0).
    pub origin: [f32; 2],
    /// Cell size, metres.
    pub res_m: f32,
    /// Columns.
    pub nx: usize,
    /// Rows.
    pub ny: usize,
    /// Tiles of `TILE x TILE` cells, row-major over the window, each a [`TileRef`]: a tile no
    /// segment came within `CAP_M` of holds no cells (all at the cap), nor does one wholly far
    /// out on one side ([`RoadField::fill`], [`RoadField::fill_window`]), so the field's
    /// memory follows the drive's length, not the area of its bounding box.
    tiles: Vec<TileRef>,
    /// The window's first tile column and row, and its size in tiles (the whole field's tiles
    /// for a field made by [`RoadField::new`]).
    window: TileRect,
    /// Cells of the tiles that hold distance and arc length, in tile order.
    cells: Vec<RoadTile>,
    /// Distances of the tiles whose arc length is never read (wholly on one side, at least
    /// [`RoadField::ARC_LENGTH_M`] out, [`RoadField::fill_window`]), in tile order.
    dists: Vec<[f32; TILE * TILE]>,
}

/// Where a tile's cells are: four bytes per tile, because most of a drive's bounding box is
/// far from the drive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct TileRef(u32);

impl TileRef {
    /// Every cell at `+CAP_M` (left of the drive, or beyond every segment).
    const LEFT_CAP: Self = Self(u32::MAX);
    /// Every cell at `-CAP_M`.
    const RIGHT_CAP: Self = Self(u32::MAX - 1);
    /// Index bit of the distance-only pool.
    const DIST_ONLY: u32 = 1 << 31;

    fn uniform(cap: f32) -> Self {
        if cap < 0.0 {
            Self::RIGHT_CAP
        } else {
            Self::LEFT_CAP
        }
    }

    fn decode(self) -> TileData {
        match self {
            Self::LEFT_CAP => TileData::Uniform(RoadField::CAP_M),
            Self::RIGHT_CAP => TileData::Uniform(-RoadField::CAP_M),
            Self(r) if r & Self::DIST_ONLY != 0 => TileData::Dist((r & !Self::DIST_ONLY) as usize),
            Self(r) => TileData::Cells(r as usize),
        }
    }
}

/// A tile's data on its own (carried from one window to the next; boxed, so a window's
/// uniform tiles take a few bytes each while it is made).
enum TileValue {
    Uniform(f32),
    Cells(Box<RoadTile>),
    Dist(Box<[f32; TILE * TILE]>),
}

/// A decoded [`TileRef`].
enum TileData {
    Uniform(f32),
    Cells(usize),
    Dist(usize),
}

/// A rectangle of tiles: first column and row, columns and rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct TileRect {
    x0: usize,
    y0: usize,
    nx: usize,
    ny: usize,
}

impl TileRect {
    fn contains(&self, tx: usize, ty: usize) -> bool {
        tx >= self.x0 && ty >= self.y0 && tx < self.x0 + self.nx && ty < self.y0 + self.ny
    }
    fn len(&self) -> usize {
        self.nx * self.ny
    }
    /// The whole-field tile of window tile `k`.
    fn tile_xy(&self, k: usize) -> (usize, usize) {
        (self.x0 + k % self.nx, self.y0 + k / self.nx)
    }
}

/// Cells per tile side (4 m): small enough that most of the field beyond the sidewalk can be
/// let go ([`RoadField::fill`], [`RoadField::fill_window`]).
const TILE: usize = 8;

/// Tiles filled at once by [`RoadField::fill`] (on all threads) before they are packed.
const FILL_BATCH: usize = 4096;

/// Signed distance to the centreline (left positive, metres, capped at `CAP_M`) and arc length
/// of the nearest centreline point (metres) of a tile's cells.
#[derive(Debug, Clone)]
struct RoadTile {
    dist_m: [f32; TILE * TILE],
    along_m: [f32; TILE * TILE],
}

impl RoadField {
    /// Distance cap, metres.
    pub const CAP_M: f32 = 30.0;

    /// Beyond this distance the arc length is not kept by [`RoadField::fill_window`]: the
    /// ground reads it only for the centre line's dashes (under 0.08 m), so a wide margin.
    pub const ARC_LENGTH_M: f32 = 2.0;

    /// A field of `nx x ny` cells of `res_m` metres from `origin`, every cell at the cap.
    pub fn new(origin: [f32; 2], res_m: f32, nx: usize, ny: usize) -> Self {
        let window = TileRect {
            x0: 0,
            y0: 0,
            nx: nx.div_ceil(TILE),
            ny: ny.div_ceil(TILE),
        };
        Self {
            origin,
            res_m,
            nx,
            ny,
            tiles: vec![TileRef::LEFT_CAP; window.len()],
            window,
            cells: Vec::new(),
            dists: Vec::new(),
        }
    }

    /// The geometry of a field of `nx x ny` cells of `res_m` metres from `origin` without any
    /// tile (every cell reads as the cap): what [`RoadField::window`] takes its windows of.
    pub fn without_tiles(origin: [f32; 2], res_m: f32, nx: usize, ny: usize) -> Self {
        Self {
            origin,
            res_m,
            nx,
            ny,
            tiles: Vec::new(),
            window: TileRect {
                x0: 0,
                y0: 0,
                nx: 0,
                ny: 0,
            },
            cells: Vec::new(),
            dists: Vec::new(),
        }
    }

    /// An empty window of the field `like` (same origin, cell size and cells) over the tiles
    /// that hold the square of half side `half_m` around world `(x, y)`: a sample of a point in
    /// that square reads only the window's cells. Fill it with [`RoadField::fill_window`].
    pub fn window(like: &RoadField, x: f32, y: f32, half_m: f32) -> Self {
        let tile_m = TILE as f32 * like.res_m;
        let (all_x, all_y) = (like.nx.div_ceil(TILE), like.ny.div_ceil(TILE));
        // A sample reads the cells up to one cell beyond its point.
        let reach = half_m + like.res_m;
        let range = |c: f32, o: f32, n: usize| {
            let lo = ((c - reach - o) / tile_m).floor().max(0.0) as usize;
            let hi = (((c + reach - o) / tile_m).floor().max(0.0) as usize + 1).min(n);
            (lo.min(hi), hi)
        };
        let (x0, x1) = range(x, like.origin[0], all_x);
        let (y0, y1) = range(y, like.origin[1], all_y);
        let window = TileRect {
            x0,
            y0,
            nx: x1 - x0,
            ny: y1 - y0,
        };
        Self {
            origin: like.origin,
            res_m: like.res_m,
            nx: like.nx,
            ny: like.ny,
            tiles: vec![TileRef::LEFT_CAP; window.len()],
            window,
            cells: Vec::new(),
            dists: Vec::new(),
        }
    }

    /// Whether world `(x, y)` lies in the square a window was made for at least `margin_m`
    /// inside its edge (always for a whole field): the window can serve samples up to
    /// `margin_m` away from there.
    pub fn covers(&self, x: f32, y: f32, margin_m: f32) -> bool {
        let tile_m = TILE as f32 * self.res_m;
        let w = &self.window;
        let inside = |c: f32, o: f32, t0: usize, n: usize, all: usize| {
            let lo = o + t0 as f32 * tile_m;
            let hi = o + (t0 + n) as f32 * tile_m;
            (t0 == 0 || c - margin_m - self.res_m >= lo)
                && (t0 + n >= all || c + margin_m + self.res_m < hi)
        };
        inside(x, self.origin[0], w.x0, w.nx, self.nx.div_ceil(TILE))
            && inside(y, self.origin[1], w.y0, w.ny, self.ny.div_ceil(TILE))
    }

    /// Window tile and cell of cell `(i, j)`, when the window holds it.
    fn index(&self, i: usize, j: usize) -> Option<(usize, usize)> {
        let (tx, ty) = (i / TILE, j / TILE);
        let w = &self.window;
        w.contains(tx, ty)
            .then(|| ((ty - w.y0) * w.nx + tx - w.x0, (j % TILE) * TILE + i % TILE))
    }

    /// Cell `(i, j)`: signed distance and arc length (0 where the tile keeps no arc length; the
    /// cap and 0 outside a window).
    pub fn cell(&self, i: usize, j: usize) -> (f32, f32) {
        let Some((t, c)) = self.index(i, j) else {
            return (Self::CAP_M, 0.0);
        };
        match self.tiles[t].decode() {
            TileData::Cells(k) => (self.cells[k].dist_m[c], self.cells[k].along_m[c]),
            TileData::Dist(k) => (self.dists[k][c], 0.0),
            TileData::Uniform(d) => (d, 0.0),
        }
    }

    /// Tile `t`'s data (`t` a window tile) as a standalone value.
    fn tile_value(&self, t: usize) -> TileValue {
        match self.tiles[t].decode() {
            TileData::Cells(k) => TileValue::Cells(Box::new(self.cells[k].clone())),
            TileData::Dist(k) => TileValue::Dist(Box::new(self.dists[k])),
            TileData::Uniform(d) => TileValue::Uniform(d),
        }
    }

    /// Window tile `t`'s value taken from `other`, when `other`'s window holds that tile.
    fn tile_from(&self, other: &RoadField, t: usize) -> Option<TileValue> {
        let (tx, ty) = self.window.tile_xy(t);
        let w = &other.window;
        w.contains(tx, ty)
            .then(|| other.tile_value((ty - w.y0) * w.nx + tx - w.x0))
    }

    /// Fills the window's tiles from `cell`, as the whole field is after the town's placement:
    /// a tile that lies, with the one-cell ring around it, wholly on one side of the centreline
    /// and at least `min_m` from it is the cap on that side (every bilinear sample touching it
    /// reads corners on one side at least `min_m` away, so [`RoadField::sample`] stays exact
    /// wherever it returns less than `min_m` and stays at least `min_m` elsewhere, where the
    /// nearest arc length reads 0); one that lies so at least [`RoadField::ARC_LENGTH_M`] out
    /// keeps its distances only (the arc length `sample` returns stays exact wherever its
    /// distance is under that); the others keep their cells. The tiles that `previous` (a
    /// window of the same field, filled the same way) holds are taken from it.
    pub fn fill_window(
        &mut self,
        min_m: f32,
        previous: Option<&RoadField>,
        cell: impl Fn(usize, usize) -> (f32, f32) + Sync,
    ) {
        use rayon::prelude::*;
        let values: Vec<TileValue> = (0..self.tiles.len())
            .into_par_iter()
            .map(|t| {
                if let Some(v) = previous.and_then(|p| self.tile_from(p, t)) {
                    return v;
                }
                let (tx, ty) = self.window.tile_xy(t);
                self.compute_tile(tx, ty, min_m, Some(Self::ARC_LENGTH_M), &cell)
            })
            .collect();
        let cells = values
            .iter()
            .filter(|v| matches!(v, TileValue::Cells(_)))
            .count();
        let dists = values
            .iter()
            .filter(|v| matches!(v, TileValue::Dist(_)))
            .count();
        self.cells = Vec::with_capacity(cells);
        self.dists = Vec::with_capacity(dists);
        for (t, v) in values.into_iter().enumerate() {
            self.tiles[t] = self.push_tile(v);
        }
    }

    /// Puts `v`'s cells into their pool (none for a uniform tile) and returns its reference.
    fn push_tile(&mut self, v: TileValue) -> TileRef {
        match v {
            TileValue::Uniform(d) => TileRef::uniform(d),
            TileValue::Dist(d) => {
                self.dists.push(*d);
                TileRef(TileRef::DIST_ONLY | (self.dists.len() - 1) as u32)
            }
            TileValue::Cells(c) => {
                self.cells.push(*c);
                TileRef((self.cells.len() - 1) as u32)
            }
        }
    }

    /// Tile `(tx, ty)` (whole-field tile) from `cell`: the cap on its side when no segment
    /// reaches it or it lies, with its ring, wholly on one side at least `min_m` out; its
    /// distances only when `arc_m` is given and it lies so at least `arc_m` out; else its cells.
    /// Each cell of the tile and its ring is computed once.
    fn compute_tile(
        &self,
        tx: usize,
        ty: usize,
        min_m: f32,
        arc_m: Option<f32>,
        cell: &(impl Fn(usize, usize) -> (f32, f32) + Sync),
    ) -> TileValue {
        const SIDE: usize = TILE + 2;
        let (i0, i1, j0, j1) = self.ring(tx, ty);
        let mut block = [0.0f32; SIDE * SIDE];
        let mut tile = RoadTile {
            dist_m: [Self::CAP_M; TILE * TILE],
            along_m: [0.0; TILE * TILE],
        };
        let mut reached = false;
        for j in j0..=j1 {
            for i in i0..=i1 {
                let (d, along) = cell(i, j);
                block[(j - j0) * SIDE + i - i0] = d;
                if i / TILE == tx && j / TILE == ty {
                    let c = (j % TILE) * TILE + i % TILE;
                    tile.dist_m[c] = d;
                    tile.along_m[c] = along;
                    reached |= d != Self::CAP_M || along != 0.0;
                }
            }
        }
        if !reached {
            return TileValue::Uniform(Self::CAP_M);
        }
        let dist = |i: usize, j: usize| block[(j - j0) * SIDE + i - i0];
        if let Some(cap) = self.far_side(tx, ty, min_m, dist) {
            TileValue::Uniform(cap)
        } else if arc_m.is_some_and(|m| self.far_side(tx, ty, m, dist).is_some()) {
            TileValue::Dist(Box::new(tile.dist_m))
        } else {
            TileValue::Cells(Box::new(tile))
        }
    }

    /// Tiles that hold their cells (distances, with or without arc lengths).
    pub fn tiles_with_cells(&self) -> usize {
        self.cells.len() + self.dists.len()
    }

    /// Tiles that hold arc lengths.
    pub fn tiles_with_arc_length(&self) -> usize {
        self.cells.len()
    }

    /// Lets go of the cells of every tile [`RoadField::fill_window`] would make the cap at
    /// `min_m`, and of the arc lengths of those it would keep as distances only: the whole
    /// field after placement, which the tests check the fills and the windows against.
    /// Returns the tiles let go.
    #[cfg(test)]
    pub fn forget_beyond(&mut self, min_m: f32) -> usize {
        let dist = |i: usize, j: usize| self.cell(i, j).0;
        // Per tile holding cells: its cap when it goes, whether it keeps its arc lengths.
        let verdicts: Vec<(usize, Option<f32>, bool)> = (0..self.tiles.len())
            .filter(|&t| !matches!(self.tiles[t].decode(), TileData::Uniform(_)))
            .map(|t| {
                let (tx, ty) = self.window.tile_xy(t);
                let cap = self.far_side(tx, ty, min_m, dist);
                let arc = matches!(self.tiles[t].decode(), TileData::Cells(_))
                    && self.far_side(tx, ty, Self::ARC_LENGTH_M, dist).is_none();
                (t, cap, arc)
            })
            .collect();
        // The cells pool is in tile order and only shrinks, so it compacts in place; the
        // distance-only tiles go to a new pool.
        let mut dists = Vec::with_capacity(self.dists.len());
        let mut cells_kept = 0usize;
        let mut forgotten = 0;
        for (t, cap, arc) in verdicts {
            let data = self.tiles[t].decode();
            if let Some(cap) = cap {
                self.tiles[t] = TileRef::uniform(cap);
                forgotten += 1;
                continue;
            }
            let dist_only = |d: [f32; TILE * TILE], dists: &mut Vec<_>| {
                dists.push(d);
                TileRef(TileRef::DIST_ONLY | (dists.len() - 1) as u32)
            };
            self.tiles[t] = match data {
                TileData::Cells(k) if arc => {
                    self.cells.swap(cells_kept, k);
                    cells_kept += 1;
                    TileRef((cells_kept - 1) as u32)
                }
                TileData::Cells(k) => dist_only(self.cells[k].dist_m, &mut dists),
                TileData::Dist(k) => dist_only(self.dists[k], &mut dists),
                TileData::Uniform(d) => TileRef::uniform(d),
            };
        }
        self.cells.truncate(cells_kept);
        self.cells.shrink_to_fit();
        dists.shrink_to_fit();
        self.dists = dists;
        forgotten
    }
    /// Fills every tile from `cell(i, j)` (signed distance, arc length; `(CAP_M, 0)` where no
    /// segment reaches), keeping no cells for the tiles that lie, with their ring, wholly on
    /// one side at least `min_m` out (the cap on their side), so those are never held. Tiles are filled in parallel, in batches packed in tile order; `cell` must
    /// not depend on the order.
    pub fn fill(&mut self, min_m: f32, cell: impl Fn(usize, usize) -> (f32, f32) + Sync) {
        use rayon::prelude::*;
        self.cells.clear();
        self.dists.clear();
        for batch in (0..self.tiles.len()).step_by(FILL_BATCH) {
            let end = (batch + FILL_BATCH).min(self.tiles.len());
            let filled: Vec<(usize, TileValue)> = (batch..end)
                .into_par_iter()
                .map(|t| {
                    let (tx, ty) = self.window.tile_xy(t);
                    (t, self.compute_tile(tx, ty, min_m, None, &cell))
                })
                .collect();
            for (t, tile) in filled {
                self.tiles[t] = self.push_tile(tile);
            }
        }
        self.cells.shrink_to_fit();
    }

    /// The cells of tile `(tx, ty)` and the one-cell ring around it, clipped to the field:
    /// columns `i0..=i1`, rows `j0..=j1`.
    fn ring(&self, tx: usize, ty: usize) -> (usize, usize, usize, usize) {
        (
            (tx * TILE).saturating_sub(1),
            ((tx + 1) * TILE).min(self.nx - 1),
            (ty * TILE).saturating_sub(1),
            ((ty + 1) * TILE).min(self.ny - 1),
        )
    }

    /// The cap on tile `(tx, ty)`'s side when the tile's cells and the one-cell ring around it (as
    /// `dist(i, j)` gives them) all lie on one side at least `min_m` out.
    fn far_side(
        &self,
        tx: usize,
        ty: usize,
        min_m: f32,
        dist: impl Fn(usize, usize) -> f32,
    ) -> Option<f32> {
        let (i0, i1, j0, j1) = self.ring(tx, ty);
        let side = dist(tx * TILE, ty * TILE).signum();
        let one_side_far = (j0..=j1).all(|j| {
            (i0..=i1).all(|i| {
                let d = dist(i, j);
                d.signum() == side && d.abs() >= min_m
            })
        });
        one_side_far.then_some(side * Self::CAP_M)
    }

    /// Distance to the centreline (bilinear on the signed field) and the nearest arc length.
    pub fn sample(&self, x: f32, y: f32) -> (f32, f32) {
        let u = (x - self.origin[0]) / self.res_m - 0.5;
        let v = (y - self.origin[1]) / self.res_m - 0.5;
        if u < 0.0 || v < 0.0 || u >= (self.nx - 1) as f32 || v >= (self.ny - 1) as f32 {
            return (Self::CAP_M, 0.0);
        }
        let (i, j) = (u as usize, v as usize);
        let (fu, fv) = (u - i as f32, v - j as f32);
        let at = |ii: usize, jj: usize| self.cell(ii, jj).0;
        let d = lerp(
            lerp(at(i, j), at(i + 1, j), fu),
            lerp(at(i, j + 1), at(i + 1, j + 1), fu),
            fv,
        )
        .abs();
        let ni = if fu < 0.5 { i } else { i + 1 };
        let nj = if fv < 0.5 { j } else { j + 1 };
        (d, self.cell(ni, nj).1)
    }
}

/// Half width of the asphalt, metres.
pub const ROAD_HALF_WIDTH_M: f32 = 4.2;
/// Outer edge of the sidewalk, metres from the centreline.
pub const SIDEWALK_OUTER_M: f32 = 6.5;

/// Surface appearance of a primitive.
#[derive(Debug, Clone)]
pub enum Material {
    /// One colour.
    Solid {
        /// Colour.
        rgb: Rgb,
    },
    /// Fractal noise between two colours (plaster, bark, foliage, fabric).
    Noise {
        /// Dark colour.
        a: Rgb,
        /// Light colour.
        b: Rgb,
        /// Base frequency, cycles per metre.
        freq: f32,
        /// Noise seed.
        seed: u32,
    },
    /// Building facade: wall with a grid of windows, floor by floor.
    Facade {
        /// Wall colour.
        wall: Rgb,
        /// Glass colour.
        glass: Rgb,
        /// Window cell width, metres.
        cell_w_m: f32,
        /// Floor height, metres.
        cell_h_m: f32,
        /// Noise seed.
        seed: u32,
    },
    /// Wooden planks along u (floors, shelves).
    Planks {
        /// Colour.
        wood: Rgb,
        /// Plank width, metres.
        width_m: f32,
        /// Noise seed.
        seed: u32,
    },
    /// Stripes or tiles (wallpaper, tiled floors): `period_m` along u, and along v when `tiles`.
    Pattern {
        /// First colour.
        a: Rgb,
        /// Second colour.
        b: Rgb,
        /// Period, metres.
        period_m: f32,
        /// Checker tiles rather than vertical stripes.
        tiles: bool,
        /// Noise seed.
        seed: u32,
    },
    /// A poster: blocky random colours.
    Poster {
        /// Noise seed.
        seed: u32,
    },
    /// Vehicle paint with a dark window band.
    Car {
        /// Paint colour.
        paint: Rgb,
        /// Noise seed.
        seed: u32,
    },
    /// The town's ground: asphalt, lane markings, sidewalk, grass, from the road field the
    /// renderer passes ([`Material::albedo`]).
    TownGround {
        /// Noise seed.
        seed: u32,
    },
}

impl Material {
    /// Albedo at world point `p` with surface coordinates `uv` (metres), seen with a pixel
    /// footprint of `footprint_m` metres; the town's ground reads `road` (grass without one).
    pub fn albedo(
        &self,
        p: [f32; 3],
        uv: [f32; 2],
        footprint_m: f32,
        road: Option<&RoadField>,
    ) -> Rgb {
        match self {
            Material::Solid { rgb } => *rgb,
            Material::Noise { a, b, freq, seed } => {
                mix(*a, *b, fbm(p, *freq, footprint_m, 5, *seed))
            }
            Material::Facade {
                wall,
                glass,
                cell_w_m,
                cell_h_m,
                seed,
            } => facade(
                p,
                uv,
                footprint_m,
                *wall,
                *glass,
                [*cell_w_m, *cell_h_m],
                *seed,
            ),
            Material::Planks {
                wood,
                width_m,
                seed,
            } => planks(uv, footprint_m, *wood, *width_m, *seed),
            Material::Pattern {
                a,
                b,
                period_m,
                tiles,
                seed,
            } => pattern(p, uv, footprint_m, [*a, *b], *period_m, *tiles, *seed),
            Material::Poster { seed } => {
                let cell = 0.12;
                let (i, j) = ((uv[0] / cell).floor() as i32, (uv[1] / cell).floor() as i32);
                let c = [
                    hash3(i, j, 1, *seed),
                    hash3(i, j, 2, *seed),
                    hash3(i, j, 3, *seed),
                ];
                mix([0.5, 0.5, 0.5], c, resolve(cell, footprint_m))
            }
            Material::Car { paint, seed } => {
                let n = fbm(p, 6.0, footprint_m, 3, *seed);
                // The window band sits in the upper part of the body (uv[1] is height from the bottom).
                if uv[1] > 1.0 {
                    scale([0.08, 0.1, 0.12], 0.8 + 0.4 * n)
                } else {
                    scale(*paint, 0.8 + 0.3 * n)
                }
            }
            Material::TownGround { seed } => town_ground(road, p, footprint_m, *seed),
        }
    }
}

/// A facade: a noisy wall with a grid of windows above the ground floor.
#[inline]
fn facade(
    p: [f32; 3],
    uv: [f32; 2],
    footprint_m: f32,
    wall: Rgb,
    glass: Rgb,
    [cell_w_m, cell_h_m]: [f32; 2],
    seed: u32,
) -> Rgb {
    let n = fbm(p, 3.0, footprint_m, 5, seed);
    let wall_c = scale(wall, 0.75 + 0.5 * n);
    let (fu, fv) = ((uv[0] / cell_w_m).fract(), (uv[1] / cell_h_m).fract());
    let ground_floor = uv[1] < cell_h_m * 0.9;
    let in_window = !ground_floor && (0.2..0.8).contains(&fu) && (0.25..0.8).contains(&fv);
    let cell_id = hash3(
        (uv[0] / cell_w_m) as i32,
        (uv[1] / cell_h_m) as i32,
        0,
        seed,
    );
    let glass_c = scale(glass, 0.6 + 0.6 * cell_id + 0.2 * n);
    let sharp = if in_window { glass_c } else { wall_c };
    let mean = mix(wall_c, glass_c, 0.33);
    mix(
        mean,
        sharp,
        resolve(cell_w_m.min(cell_h_m) * 0.6, footprint_m),
    )
}

/// Planks of width `width_m` with seams and grain.
#[inline]
fn planks(uv: [f32; 2], footprint_m: f32, wood: Rgb, width_m: f32, seed: u32) -> Rgb {
    let row = (uv[1] / width_m).floor() as i32;
    let shade = 0.7 + 0.5 * hash3(row, 0, 0, seed);
    let grain = fbm(
        [uv[0] * 0.3, uv[1] * 8.0, row as f32],
        2.0,
        footprint_m,
        4,
        seed,
    );
    let seam = (uv[1] / width_m).fract() < 0.06;
    let sharp = if seam {
        scale(wood, 0.35)
    } else {
        scale(wood, shade * (0.7 + 0.5 * grain))
    };
    mix(scale(wood, 0.75), sharp, resolve(width_m, footprint_m))
}

/// Stripes (or tiles) of the two colours `ab` with period `period_m`.
#[inline]
fn pattern(
    p: [f32; 3],
    uv: [f32; 2],
    footprint_m: f32,
    [a, b]: [Rgb; 2],
    period_m: f32,
    tiles: bool,
    seed: u32,
) -> Rgb {
    let su = ((uv[0] / period_m).floor() as i32) & 1;
    let sv = if tiles {
        ((uv[1] / period_m).floor() as i32) & 1
    } else {
        0
    };
    let n = fbm(p, 4.0, footprint_m, 4, seed);
    let sharp = if su ^ sv == 0 { a } else { b };
    let c = mix(mix(a, b, 0.5), sharp, resolve(period_m, footprint_m));
    scale(c, 0.8 + 0.4 * n)
}

/// The town's ground: asphalt with lane markings, sidewalk tiles, grass, by the distance to
/// the road.
#[inline]
fn town_ground(field: Option<&RoadField>, p: [f32; 3], footprint_m: f32, seed: u32) -> Rgb {
    let (d, along) = field.map_or((RoadField::CAP_M, 0.0), |f| f.sample(p[0], p[1]));
    let n = fbm(p, 2.5, footprint_m, 6, seed);
    if d < ROAD_HALF_WIDTH_M {
        let asphalt = scale([0.24, 0.24, 0.25], 0.45 + 1.1 * n);
        // Dashed centre line (3 m dash, 3 m gap) and solid edge lines.
        let centre = d < 0.08 && (along / 6.0).fract() < 0.5;
        let edge = (d - (ROAD_HALF_WIDTH_M - 0.35)).abs() < 0.08;
        let marking_w = resolve(0.3, footprint_m);
        if centre || edge {
            mix(asphalt, [0.85, 0.85, 0.8], marking_w)
        } else {
            asphalt
        }
    } else if d < SIDEWALK_OUTER_M {
        let tile = (((p[0] / 0.6).floor() as i32 + (p[1] / 0.6).floor() as i32) & 1) as f32;
        let c = scale([0.55, 0.53, 0.5], 0.8 + 0.2 * n);
        scale(c, 1.0 - 0.12 * tile * resolve(0.6, footprint_m))
    } else {
        let g = fbm(p, 1.5, footprint_m, 6, seed.wrapping_add(17));
        mix([0.18, 0.28, 0.1], [0.42, 0.45, 0.2], g)
    }
}

/// Simple outdoor lighting: ambient plus a sun from the south-west, a little above the horizon.
pub fn sun_shading(normal: [f32; 3]) -> f32 {
    const SUN: [f32; 3] = [0.48, 0.36, 0.8];
    let d = normal[0] * SUN[0] + normal[1] * SUN[1] + normal[2] * SUN[2];
    0.45 + 0.6 * d.max(0.0)
}

/// Indoor lighting: ceiling light plus a window side.
pub fn room_shading(normal: [f32; 3]) -> f32 {
    0.55 + 0.3 * normal[2].max(0.0) + 0.2 * normal[0].max(0.0) + 0.1 * (-normal[1]).max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_deterministic_bounded_and_varied() {
        let a = value_noise3([1.3, 2.7, -0.4], 5);
        assert_eq!(a, value_noise3([1.3, 2.7, -0.4], 5));
        let samples: Vec<f32> = (0..200)
            .map(|i| fbm([i as f32 * 0.37, 0.5, 0.1], 1.0, 0.0, 5, 1))
            .collect();
        assert!(samples.iter().all(|v| (0.0..=1.0).contains(v)));
        let mean = samples.iter().sum::<f32>() / 200.0;
        let var = samples.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / 200.0;
        assert!(var > 1e-3, "texture must carry detail, variance {var}");
    }

    #[test]
    fn far_away_detail_fades_to_the_mean() {
        let near: Vec<f32> = (0..100)
            .map(|i| fbm([i as f32 * 0.11, 0.0, 0.0], 4.0, 0.001, 5, 2))
            .collect();
        let far: Vec<f32> = (0..100)
            .map(|i| fbm([i as f32 * 0.11, 0.0, 0.0], 4.0, 10.0, 5, 2))
            .collect();
        let spread = |v: &[f32]| {
            v.iter().cloned().fold(f32::MIN, f32::max) - v.iter().cloned().fold(f32::MAX, f32::min)
        };
        assert!(spread(&far) < 0.1 && spread(&near) > 0.4);
    }
}
