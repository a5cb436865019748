//! The `driving` world: a KITTI-like town built around the drive (road with markings,
//! sidewalks, grass, building facades, poles, trees, parked cars).

use super::scene::{Primitive, Scene, Shape};
use super::texture::{Material, ROAD_HALF_WIDTH_M, RoadField, SIDEWALK_OUTER_M};
use super::trajectory::SplineTrajectory;
use rand::Rng;
use std::sync::Arc;

/// A point of the drive's centreline.
#[derive(Debug, Clone, Copy)]
struct PathPoint {
    x: f32,
    y: f32,
    yaw: f32,
    along_m: f32,
}

fn sample_path(traj: &SplineTrajectory, t_end: f64) -> Vec<PathPoint> {
    let mut out = Vec::new();
    let mut along = 0.0f32;
    let mut last: Option<(f32, f32)> = None;
    let steps = (t_end / 0.02).ceil() as usize;
    for k in 0..=steps {
        let p = traj.world_from_body(k as f64 * 0.02);
        let (x, y) = (p.translation.vector.x as f32, p.translation.vector.y as f32);
        let d = last.map(|(lx, ly)| ((x - lx).powi(2) + (y - ly).powi(2)).sqrt());
        if d.is_none() || d.is_some_and(|d| d >= 1.0) {
            along += d.unwrap_or(0.0);
            let f = p.rotation * nalgebra::Vector3::x();
            out.push(PathPoint {
                x,
                y,
                yaw: f.y.atan2(f.x) as f32,
                along_m: along,
            });
            last = Some((x, y));
        }
    }
    out
}

/// A centreline segment and the cells its distance is rastered into (within the cap).
struct Segment {
    a: PathPoint,
    b: PathPoint,
    i: (u32, u32),
    j: (u32, u32),
}

/// The drive's centreline as the road field's cells are made from it: the segments, and per
/// bucket of cells the segments whose cap-wide box reaches it, in path order. What a town keeps
/// to make the road field's tiles around the camera while it renders ([`RoadWindow`]).
pub struct RoadSource {
    /// Geometry of the field (origin, cell size, cells), without tiles.
    geometry: RoadField,
    segments: Vec<Segment>,
    buckets_x: usize,
    /// Segments of bucket `b`: `members[starts[b]..starts[b + 1]]`.
    starts: Vec<u32>,
    members: Vec<u32>,
}

/// Cells per side of a bucket of the segment index (16 m).
const BUCKET: usize = 32;

impl RoadSource {
    /// The source of `path`'s road field.
    fn new(path: &[PathPoint]) -> Self {
        const RES_M: f32 = 0.5;
        let cap = RoadField::CAP_M;
        let (mut minx, mut miny, mut maxx, mut maxy) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
        for p in path {
            minx = minx.min(p.x);
            miny = miny.min(p.y);
            maxx = maxx.max(p.x);
            maxy = maxy.max(p.y);
        }
        let origin = [minx - cap - 2.0, miny - cap - 2.0];
        let nx = ((maxx - minx + 2.0 * cap + 4.0) / RES_M).ceil() as usize;
        let ny = ((maxy - miny + 2.0 * cap + 4.0) / RES_M).ceil() as usize;
        let pairs: Vec<(PathPoint, PathPoint)> = if path.len() == 1 {
            vec![(path[0], path[0])]
        } else {
            path.windows(2).map(|w| (w[0], w[1])).collect()
        };
        let segments: Vec<Segment> = pairs
            .into_iter()
            .map(|(a, b)| {
                let i0 = (((a.x.min(b.x) - cap - origin[0]) / RES_M).floor().max(0.0)) as usize;
                let i1 = (((a.x.max(b.x) + cap - origin[0]) / RES_M).ceil() as usize).min(nx - 1);
                let j0 = (((a.y.min(b.y) - cap - origin[1]) / RES_M).floor().max(0.0)) as usize;
                let j1 = (((a.y.max(b.y) + cap - origin[1]) / RES_M).ceil() as usize).min(ny - 1);
                Segment {
                    a,
                    b,
                    i: (i0 as u32, i1 as u32),
                    j: (j0 as u32, j1 as u32),
                }
            })
            .collect();
        // Which segments reach each bucket, in path order, as compressed rows.
        let buckets_x = nx.div_ceil(BUCKET);
        let n_buckets = buckets_x * ny.div_ceil(BUCKET);
        let buckets_of = |s: &Segment| {
            let (i, j) = (s.i, s.j);
            (j.0 as usize / BUCKET..=j.1 as usize / BUCKET).flat_map(move |bj| {
                (i.0 as usize / BUCKET..=i.1 as usize / BUCKET).map(move |bi| bj * buckets_x + bi)
            })
        };
        let mut starts = vec![0u32; n_buckets + 1];
        for s in &segments {
            for b in buckets_of(s) {
                starts[b + 1] += 1;
            }
        }
        for b in 0..n_buckets {
            starts[b + 1] += starts[b];
        }
        let mut fill: Vec<u32> = starts[..n_buckets].to_vec();
        let mut members = vec![0u32; starts[n_buckets] as usize];
        for (k, s) in segments.iter().enumerate() {
            for b in buckets_of(s) {
                members[fill[b] as usize] = k as u32;
                fill[b] += 1;
            }
        }
        Self {
            geometry: RoadField::without_tiles(origin, RES_M, nx, ny),
            segments,
            buckets_x,
            starts,
            members,
        }
    }

    /// Cell `(i, j)`: of the segments whose cap-wide box holds it, in path order, the first
    /// nearest one's signed distance (left of the drive positive, so bilinear sampling stays
    /// exact across the centreline, where the lane marking is drawn) and arc length;
    /// `(CAP_M, 0)` where none reaches.
    fn cell(&self, i: usize, j: usize) -> (f32, f32) {
        let g = &self.geometry;
        let mut best = (RoadField::CAP_M, 0.0f32);
        let cx = g.origin[0] + (i as f32 + 0.5) * g.res_m;
        let cy = g.origin[1] + (j as f32 + 0.5) * g.res_m;
        let b = (j / BUCKET) * self.buckets_x + i / BUCKET;
        for &k in &self.members[self.starts[b] as usize..self.starts[b + 1] as usize] {
            let Segment { a, b, i: ir, j: jr } = &self.segments[k as usize];
            let (iu, ju) = (i as u32, j as u32);
            if iu < ir.0 || iu > ir.1 || ju < jr.0 || ju > jr.1 {
                continue;
            }
            let (sx, sy) = (b.x - a.x, b.y - a.y);
            let len2 = (sx * sx + sy * sy).max(1e-9);
            let u = (((cx - a.x) * sx + (cy - a.y) * sy) / len2).clamp(0.0, 1.0);
            let (px, py) = (a.x + u * sx, a.y + u * sy);
            let d = ((cx - px).powi(2) + (cy - py).powi(2)).sqrt();
            if d < best.0.abs() {
                let side = sx * (cy - a.y) - sy * (cx - a.x);
                best = (
                    if side >= 0.0 { d } else { -d },
                    a.along_m + u * (b.along_m - a.along_m),
                );
            }
        }
        best
    }

    /// The whole field, without the cells of tiles that lie wholly beyond `forget_m` on one
    /// side ([`RoadField::fill`]).
    fn whole_field(&self, forget_m: f32) -> RoadField {
        let g = &self.geometry;
        let mut field = RoadField::new(g.origin, g.res_m, g.nx, g.ny);
        field.fill(forget_m, |i, j| self.cell(i, j));
        field
    }
}

/// The road field of `path`, without the cells of tiles that lie wholly beyond `forget_m` on
/// one side ([`RoadField::fill`]).
#[cfg(test)]
fn build_road_field(path: &[PathPoint], forget_m: f32) -> RoadField {
    RoadSource::new(path).whole_field(forget_m)
}

/// The road field the town's ground is shaded with, around the camera: a window of the field
/// as the whole drive's field would be after placement ([`RoadField::fill_window`] at the
/// sidewalk's margin), made again from the [`RoadSource`] when the camera nears its edge,
/// keeping the tiles the old window and the new one share.
pub struct RoadWindow {
    source: Arc<RoadSource>,
    field: Option<RoadField>,
    /// Farthest distance from the camera a sample is read at (the camera's range).
    range_m: f32,
}

/// How far the camera may move from a window's centre before the window is made again.
const WINDOW_SLACK_M: f32 = 8.0;

impl RoadWindow {
    /// An empty window over `source` for a camera that reads the ground up to `range_m` away.
    pub fn new(source: Arc<RoadSource>, range_m: f32) -> Self {
        Self {
            source,
            field: None,
            range_m,
        }
    }

    /// The field around world `(x, y)`: every sample up to `range_m` from there reads what the
    /// whole drive's field gives.
    pub fn around(&mut self, x: f32, y: f32) -> &RoadField {
        let reach = self.range_m + 1.0;
        if self.field.as_ref().is_some_and(|f| f.covers(x, y, reach)) {
            return self.field.as_ref().expect("checked above");
        }
        let mut next = RoadField::window(&self.source.geometry, x, y, reach + WINDOW_SLACK_M);
        let source = &self.source;
        next.fill_window(GRASS_FIELD_M, self.field.as_ref(), |i, j| source.cell(i, j));
        self.field.insert(next)
    }
}

const FACADE_COLOURS: [[f32; 3]; 8] = [
    [0.72, 0.62, 0.5],
    [0.6, 0.35, 0.28],
    [0.8, 0.78, 0.72],
    [0.55, 0.55, 0.58],
    [0.85, 0.75, 0.55],
    [0.45, 0.4, 0.36],
    [0.7, 0.5, 0.4],
    [0.62, 0.66, 0.6],
];
const CAR_COLOURS: [[f32; 3]; 6] = [
    [0.7, 0.1, 0.1],
    [0.1, 0.2, 0.6],
    [0.85, 0.85, 0.85],
    [0.1, 0.1, 0.1],
    [0.5, 0.5, 0.52],
    [0.2, 0.45, 0.3],
];

/// True when every probe point of a yaw-oriented rectangle is at least `clearance_m` from the
/// centreline.
fn clear_of_road(
    field: &RoadField,
    cx: f32,
    cy: f32,
    yaw: f32,
    half: [f32; 2],
    clearance_m: f32,
) -> bool {
    let (c, s) = (yaw.cos(), yaw.sin());
    for fu in [-1.0f32, -0.5, 0.0, 0.5, 1.0] {
        for fv in [-1.0f32, 0.0, 1.0] {
            let (lx, ly) = (fu * half[0], fv * half[1]);
            let (x, y) = (cx + c * lx - s * ly, cy + s * lx + c * ly);
            if field.sample(x, y).0 < clearance_m {
                return false;
            }
        }
    }
    true
}

/// How far from the centreline a building keeps every probe point, metres: the farthest
/// distance the town's placement compares the road field against.
const BUILDING_CLEARANCE_M: f32 = 8.5;

/// Distance from the centreline beyond which the road field the ground is shaded with keeps no
/// cells ([`RoadWindow`]): the ground's shading only tells grass from sidewalk beyond the road,
/// so the cells far out on one side can go (exact with a margin for rounding in the bilinear
/// sample). The sidewalk's outer edge plus a margin.
const GRASS_FIELD_M: f32 = SIDEWALK_OUTER_M + 0.5;

/// A town: its scene (the ground shaded from a road field the caller passes to the renderer)
/// and the source of its road field.
pub struct Town {
    /// Primitives and the ground.
    pub scene: Scene,
    /// What the ground's road field is made from ([`RoadWindow`]).
    pub road: RoadSource,
}

/// Builds the town around `traj` (covering `t_end` seconds of it).
pub fn build_town(traj: &SplineTrajectory, t_end: f64, rng: &mut impl Rng) -> Town {
    let path = sample_path(traj, t_end);
    let road = RoadSource::new(&path);
    // Placement reads the field up to the building clearance; beyond it only "farther" counts,
    // so the tiles wholly beyond it (with a margin for rounding) are never held. The whole
    // field goes once the town is placed: the rendering makes windows of it.
    let field = road.whole_field(BUILDING_CLEARANCE_M + 0.5);
    let mut prims: Vec<Primitive> = Vec::new();
    // Each side of the road gets its own frontage walk.
    for side in [1.0f32, -1.0] {
        let mut next_building = [
            rng.random_range(0.0..10.0f32),
            rng.random_range(0.0..30.0f32),
        ];
        let mut next_pole = rng.random_range(5.0..20.0f32);
        let mut next_car = rng.random_range(5.0..30.0f32);
        let mut next_tree = rng.random_range(5.0..25.0f32);
        for p in &path {
            let at = Roadside {
                p,
                n: (-p.yaw.sin() * side, p.yaw.cos() * side),
                f: (p.yaw.cos(), p.yaw.sin()),
                field: &field,
            };
            // Frontage buildings, and a taller back row that fills junctions and gaps.
            for (row, next) in next_building.iter_mut().enumerate() {
                if p.along_m >= *next {
                    *next = building(&at, row, rng, &mut prims);
                }
            }
            if p.along_m >= next_pole {
                next_pole = pole(&at, rng, &mut prims);
            }
            if p.along_m >= next_car {
                next_car = parked_car(&at, rng, &mut prims);
            }
            if p.along_m >= next_tree {
                next_tree = tree(&at, rng, &mut prims);
            }
        }
    }
    drop(field);
    let ground = Material::TownGround {
        seed: rng_seed(rng),
    };
    Town {
        scene: Scene::new(prims, Some(ground), 4.0),
        road,
    }
}

/// A point of the drive with the directions to place things beside it.
struct Roadside<'a> {
    p: &'a PathPoint,
    /// Lateral unit vector towards this side of the road.
    n: (f32, f32),
    /// Forward unit vector.
    f: (f32, f32),
    field: &'a RoadField,
}

/// Maybe a building of row `row` (0: frontage, 1: the taller back row) beside `at`; returns
/// where along the drive the next one of that row goes.
fn building(at: &Roadside, row: usize, rng: &mut impl Rng, prims: &mut Vec<Primitive>) -> f32 {
    let (p, field) = (at.p, at.field);
    let ((nx, ny), (fx, fy)) = (at.n, at.f);
    let width = rng.random_range(8.0..22.0f32);
    let depth = rng.random_range(8.0..16.0f32);
    let height = rng.random_range(6.0..22.0f32) * if row == 1 { 1.5 } else { 1.0 };
    let setback = if row == 0 {
        rng.random_range(9.5..14.0f32)
    } else {
        rng.random_range(26.0..34.0f32)
    };
    let lat = setback + depth / 2.0;
    let (cx, cy) = (
        p.x + nx * lat + fx * width / 2.0,
        p.y + ny * lat + fy * width / 2.0,
    );
    if rng.random_bool(0.85)
        && clear_of_road(
            field,
            cx,
            cy,
            p.yaw,
            [width / 2.0, depth / 2.0],
            BUILDING_CLEARANCE_M,
        )
    {
        let cell_w = rng.random_range(2.2..3.5f32);
        let cell_h = rng.random_range(2.8..3.5f32);
        let wall = FACADE_COLOURS[rng.random_range(0..FACADE_COLOURS.len())];
        prims.push(Primitive {
            shape: Shape::Box {
                c: [cx, cy, height / 2.0],
                h: [width / 2.0, depth / 2.0, height / 2.0],
                cos_yaw: p.yaw.cos(),
                sin_yaw: p.yaw.sin(),
            },
            material: Material::Facade {
                wall,
                glass: [0.25, 0.3, 0.38],
                cell_w_m: cell_w,
                cell_h_m: cell_h,
                seed: rng_seed(rng),
            },
        });
    }
    p.along_m + width + rng.random_range(1.0..7.0) * if row == 1 { 3.0 } else { 1.0 }
}

/// Maybe a lamp pole at the kerb; returns where the next one goes.
fn pole(at: &Roadside, rng: &mut impl Rng, prims: &mut Vec<Primitive>) -> f32 {
    let (p, field) = (at.p, at.field);
    let (nx, ny) = at.n;
    let lat = rng.random_range(5.6..6.2f32);
    let (x, y) = (p.x + nx * lat, p.y + ny * lat);
    if field.sample(x, y).0 > 5.3 {
        prims.push(Primitive {
            shape: Shape::Cylinder {
                x,
                y,
                r: 0.12,
                z0: 0.0,
                z1: rng.random_range(5.0..8.0),
            },
            material: Material::Noise {
                a: [0.3, 0.3, 0.32],
                b: [0.55, 0.55, 0.58],
                freq: 4.0,
                seed: rng_seed(rng),
            },
        });
    }
    p.along_m + rng.random_range(18.0..35.0)
}

/// Maybe a car parked at the kerb; returns where the next one goes.
fn parked_car(at: &Roadside, rng: &mut impl Rng, prims: &mut Vec<Primitive>) -> f32 {
    let (p, field) = (at.p, at.field);
    let (nx, ny) = at.n;
    let lat = rng.random_range(5.0..5.4f32);
    let (cx, cy) = (p.x + nx * lat, p.y + ny * lat);
    let half = [2.1f32, 0.9];
    if clear_of_road(field, cx, cy, p.yaw, half, ROAD_HALF_WIDTH_M) {
        let paint = CAR_COLOURS[rng.random_range(0..CAR_COLOURS.len())];
        let s = rng_seed(rng);
        prims.push(Primitive {
            shape: Shape::Box {
                c: [cx, cy, 0.75],
                h: [half[0], half[1], 0.75],
                cos_yaw: p.yaw.cos(),
                sin_yaw: p.yaw.sin(),
            },
            material: Material::Car { paint, seed: s },
        });
    }
    p.along_m + rng.random_range(6.0..45.0)
}

/// Maybe a tree on the verge; returns where the next one goes.
fn tree(at: &Roadside, rng: &mut impl Rng, prims: &mut Vec<Primitive>) -> f32 {
    let (p, field) = (at.p, at.field);
    let (nx, ny) = at.n;
    let lat = rng.random_range(7.0..9.0f32);
    let (x, y) = (p.x + nx * lat, p.y + ny * lat);
    if field.sample(x, y).0 > 6.6 {
        let trunk_h = rng.random_range(2.0..3.5f32);
        let crown_r = rng.random_range(1.2..2.4f32);
        prims.push(Primitive {
            shape: Shape::Cylinder {
                x,
                y,
                r: 0.2,
                z0: 0.0,
                z1: trunk_h + crown_r * 0.5,
            },
            material: Material::Noise {
                a: [0.2, 0.14, 0.08],
                b: [0.4, 0.3, 0.2],
                freq: 5.0,
                seed: rng_seed(rng),
            },
        });
        prims.push(Primitive {
            shape: Shape::Sphere {
                c: [x, y, trunk_h + crown_r],
                r: crown_r,
            },
            material: Material::Noise {
                a: [0.06, 0.2, 0.05],
                b: [0.3, 0.5, 0.15],
                freq: 3.0,
                seed: rng_seed(rng),
            },
        });
    }
    p.along_m + rng.random_range(8.0..30.0)
}

fn rng_seed(rng: &mut impl Rng) -> u32 {
    rng.random()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::synthetic::texture::{ROAD_HALF_WIDTH_M, SIDEWALK_OUTER_M};
    use crate::rng::rng_for;

    /// The road field's cells `(distance, arc length)`, row-major, rastered segment by segment
    /// into every cell (the definition the tiled, indexed build must equal).
    fn reference_cells(path: &[PathPoint], like: &RoadField) -> Vec<(f32, f32)> {
        let cap = RoadField::CAP_M;
        let (origin, res, nx, ny) = (like.origin, like.res_m, like.nx, like.ny);
        let mut cells = vec![(cap, 0.0f32); nx * ny];
        for w in path.windows(2) {
            let (a, b) = (w[0], w[1]);
            let (sx, sy) = (b.x - a.x, b.y - a.y);
            let len2 = (sx * sx + sy * sy).max(1e-9);
            let i0 = (((a.x.min(b.x) - cap - origin[0]) / res).floor().max(0.0)) as usize;
            let i1 = (((a.x.max(b.x) + cap - origin[0]) / res).ceil() as usize).min(nx - 1);
            let j0 = (((a.y.min(b.y) - cap - origin[1]) / res).floor().max(0.0)) as usize;
            let j1 = (((a.y.max(b.y) + cap - origin[1]) / res).ceil() as usize).min(ny - 1);
            for j in j0..=j1 {
                let cy = origin[1] + (j as f32 + 0.5) * res;
                for i in i0..=i1 {
                    let cx = origin[0] + (i as f32 + 0.5) * res;
                    let u = (((cx - a.x) * sx + (cy - a.y) * sy) / len2).clamp(0.0, 1.0);
                    let (px, py) = (a.x + u * sx, a.y + u * sy);
                    let d = ((cx - px).powi(2) + (cy - py).powi(2)).sqrt();
                    let cell = &mut cells[j * nx + i];
                    if d < cell.0.abs() {
                        let side = sx * (cy - a.y) - sy * (cx - a.x);
                        let along = a.along_m + u * (b.along_m - a.along_m);
                        *cell = (if side >= 0.0 { d } else { -d }, along);
                    }
                }
            }
        }
        cells
    }

    /// Samples of `kept` equal those of `full` wherever either is nearer than `near_m` (the arc
    /// length where the distance is under [`RoadField::ARC_LENGTH_M`], the only place the
    /// ground reads it) and both are at least `far_m` elsewhere; returns (samples on the road, samples beyond `near_m`).
    fn samples_agree(
        full: &RoadField,
        kept: &RoadField,
        near_m: f32,
        far_m: f32,
        seed: u64,
    ) -> (usize, usize) {
        let (w, h) = (full.nx as f32 * full.res_m, full.ny as f32 * full.res_m);
        let mut rng = rng_for(seed, "samples", 0);
        let (mut near, mut far) = (0, 0);
        for _ in 0..400_000 {
            let x = full.origin[0] + rng.random_range(0.0..w);
            let y = full.origin[1] + rng.random_range(0.0..h);
            let (d, along) = full.sample(x, y);
            let (dk, along_k) = kept.sample(x, y);
            if d < near_m || dk < near_m {
                assert_eq!(d, dk, "seed {seed} at ({x}, {y})");
                if d < RoadField::ARC_LENGTH_M {
                    assert_eq!(along, along_k, "seed {seed} at ({x}, {y})");
                }
                near += usize::from(d < ROAD_HALF_WIDTH_M);
            } else {
                assert!(
                    d >= far_m && dk >= far_m,
                    "seed {seed} at ({x}, {y}): {d} / {dk}"
                );
                far += 1;
            }
        }
        (near, far)
    }

    /// A road window, moved along the drive, samples what the whole drive's field after
    /// placement samples (distance and arc length, bit for bit) everywhere within the camera's
    /// range of where it was asked for, while holding fewer tiles than the whole field.
    #[test]
    fn road_window_samples_the_whole_field_within_range() {
        for seed in [3u64, 101] {
            let traj =
                super::super::trajectory::generate_route(&mut rng_for(seed, "route", 0), 120.0);
            let path = sample_path(&traj, 120.0);
            let mut whole = build_road_field(&path, BUILDING_CLEARANCE_M + 0.5);
            whole.forget_beyond(GRASS_FIELD_M);
            let range_m = 90.0;
            let mut window = RoadWindow::new(Arc::new(RoadSource::new(&path)), range_m);
            let mut rng = rng_for(seed, "window-samples", 0);
            let (mut made, mut last_origin) = (0, None);
            for p in path.iter().step_by(7) {
                let field = window.around(p.x, p.y);
                assert!(field.covers(p.x, p.y, range_m + 1.0));
                assert!(field.tiles_with_cells() < whole.tiles_with_cells());
                let key = (field.tiles_with_cells(), field.tiles_with_arc_length());
                if last_origin != Some(key) {
                    made += 1;
                    last_origin = Some(key);
                }
                for _ in 0..2000 {
                    let r = range_m * rng.random::<f32>().sqrt();
                    let a = rng.random_range(0.0..std::f32::consts::TAU);
                    let (x, y) = (p.x + r * a.cos(), p.y + r * a.sin());
                    assert_eq!(
                        whole.sample(x, y),
                        field.sample(x, y),
                        "seed {seed} at ({x}, {y}), camera at ({}, {})",
                        p.x,
                        p.y
                    );
                }
            }
            assert!(made > 3, "seed {seed}: the window was made {made} times");
        }
    }

    /// The tiled build equals the segment-by-segment raster in every cell; built without the
    /// tiles beyond the building clearance it places the same town (every sample nearer than
    /// the clearance margin exact, the rest still beyond the clearance); forgetting the far
    /// cells after placement keeps every sample nearer than the sidewalk margin exact
    /// (distance, and the arc length near the centre line, so asphalt, markings and sidewalk
    /// shade the same) and the rest beyond the sidewalk (grass either way), while letting go of
    /// most tiles and of a good part of the kept tiles' arc lengths.
    #[test]
    fn road_field_without_far_tiles_keeps_placement_and_shading_exact() {
        for seed in [3u64, 101] {
            let traj =
                super::super::trajectory::generate_route(&mut rng_for(seed, "route", 0), 120.0);
            let path = sample_path(&traj, 120.0);
            let full = build_road_field(&path, f32::INFINITY);
            let reference = reference_cells(&path, &full);
            for j in 0..full.ny {
                for i in 0..full.nx {
                    assert_eq!(
                        full.cell(i, j),
                        reference[j * full.nx + i],
                        "seed {seed} cell ({i}, {j})"
                    );
                }
            }
            let placement_m = BUILDING_CLEARANCE_M + 0.5;
            let mut kept = build_road_field(&path, placement_m);
            samples_agree(&full, &kept, placement_m, BUILDING_CLEARANCE_M, seed);
            let before = full.tiles_with_cells();
            assert!(kept.tiles_with_cells() < before);
            kept.forget_beyond(GRASS_FIELD_M);
            let mut forgotten_after = full.clone();
            let forgotten = forgotten_after.forget_beyond(GRASS_FIELD_M);
            assert_eq!(kept.tiles_with_cells(), before - forgotten);
            assert!(
                kept.tiles_with_arc_length() * 4 < kept.tiles_with_cells() * 3,
                "seed {seed}: {} of {} kept tiles keep arc lengths",
                kept.tiles_with_arc_length(),
                kept.tiles_with_cells()
            );
            assert!(
                forgotten * 2 > before,
                "seed {seed}: only {forgotten} of {before} tiles forgotten"
            );
            let (near, far) = samples_agree(&full, &kept, GRASS_FIELD_M, SIDEWALK_OUTER_M, seed);
            assert!(
                near > 1000 && far > 1000,
                "seed {seed}: {near} on the road, {far} beyond"
            );
        }
    }
}
