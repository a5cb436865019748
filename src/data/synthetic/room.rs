//! The `room` world: a 7-Scenes-like indoor scene (textured walls, floor, ceiling, posters and
//! furniture along the walls) in which hand-held RGB-D trajectories move.

use super::scene::{Primitive, Scene, Shape};
use super::texture::Material;
use rand::Rng;

/// A room and the box the camera may move in.
pub struct Room {
    /// The scene.
    pub scene: Scene,
    /// Camera position bounds: minimum corner.
    pub camera_min: [f64; 3],
    /// Camera position bounds: maximum corner.
    pub camera_max: [f64; 3],
}

fn aabox(min: [f32; 3], max: [f32; 3], material: Material) -> Primitive {
    Primitive {
        shape: Shape::Box {
            c: [
                (min[0] + max[0]) / 2.0,
                (min[1] + max[1]) / 2.0,
                (min[2] + max[2]) / 2.0,
            ],
            h: [
                (max[0] - min[0]) / 2.0,
                (max[1] - min[1]) / 2.0,
                (max[2] - min[2]) / 2.0,
            ],
            cos_yaw: 1.0,
            sin_yaw: 0.0,
        },
        material,
    }
}

fn colour(rng: &mut impl Rng) -> [f32; 3] {
    [
        rng.random_range(0.2..0.9),
        rng.random_range(0.2..0.9),
        rng.random_range(0.2..0.9),
    ]
}

/// Builds a room from `rng` (the scene seed; trajectories use their own streams).
pub fn build_room(rng: &mut impl Rng) -> Room {
    let lx = rng.random_range(5.0..7.0f32);
    let ly = rng.random_range(4.0..6.0f32);
    let lz = rng.random_range(2.6..3.0f32);
    let seeds: Vec<u32> = (0..16).map(|_| rng.random::<u32>()).collect();
    let mut prims = room_shell(rng, [lx, ly, lz], &seeds);
    prims.extend(posters(rng, [lx, ly, lz]));
    prims.extend(furniture(rng, lx, ly));
    prims.push(rug(rng, lx, ly));
    Room {
        scene: Scene::new(prims, None, 1.0),
        camera_min: [1.3, 1.3, 1.1],
        camera_max: [(lx - 1.3) as f64, (ly - 1.3) as f64, 1.7],
    }
}

/// Floor, ceiling and four walls of an `lx` x `ly` x `lz` room: boxes outside the interior,
/// seen from inside.
fn room_shell(rng: &mut impl Rng, [lx, ly, lz]: [f32; 3], seeds: &[u32]) -> Vec<Primitive> {
    const T: f32 = 0.1; // wall thickness
    let mut prims = Vec::new();
    prims.push(aabox(
        [-T, -T, -T],
        [lx + T, ly + T, 0.0],
        Material::Planks {
            wood: [0.55, 0.38, 0.22],
            width_m: 0.18,
            seed: seeds[0],
        },
    ));
    prims.push(aabox(
        [-T, -T, lz],
        [lx + T, ly + T, lz + T],
        Material::Noise {
            a: [0.8, 0.8, 0.78],
            b: [0.95, 0.95, 0.93],
            freq: 3.0,
            seed: seeds[1],
        },
    ));
    let walls = [
        ([-T, 0.0, 0.0], [0.0, ly, lz]),
        ([lx, 0.0, 0.0], [lx + T, ly, lz]),
        ([0.0, -T, 0.0], [lx, 0.0, lz]),
        ([0.0, ly, 0.0], [lx, ly + T, lz]),
    ];
    for (k, (min, max)) in walls.iter().enumerate() {
        let m = wall_material(rng, seeds[2 + k]);
        prims.push(aabox(*min, *max, m));
    }
    prims
}

/// Six posters on the walls.
fn posters(rng: &mut impl Rng, [lx, ly, lz]: [f32; 3]) -> Vec<Primitive> {
    let mut prims = Vec::new();
    // Posters on the walls.
    for k in 0..6 {
        let w = rng.random_range(0.5..1.2f32);
        let h = rng.random_range(0.4..0.9f32);
        let z = rng.random_range(1.0..(lz - h - 0.2));
        let seed: u32 = rng.random();
        let p = match k % 4 {
            0 => {
                let y = rng.random_range(0.3..(ly - w - 0.3));
                aabox([0.0, y, z], [0.02, y + w, z + h], Material::Poster { seed })
            }
            1 => {
                let y = rng.random_range(0.3..(ly - w - 0.3));
                aabox(
                    [lx - 0.02, y, z],
                    [lx, y + w, z + h],
                    Material::Poster { seed },
                )
            }
            2 => {
                let x = rng.random_range(0.3..(lx - w - 0.3));
                aabox([x, 0.0, z], [x + w, 0.02, z + h], Material::Poster { seed })
            }
            _ => {
                let x = rng.random_range(0.3..(lx - w - 0.3));
                aabox(
                    [x, ly - 0.02, z],
                    [x + w, ly, z + h],
                    Material::Poster { seed },
                )
            }
        };
        prims.push(p);
    }
    prims
}

/// Furniture against the walls: a shelf, a cabinet, a desk, a sofa, a plant.
fn furniture(rng: &mut impl Rng, lx: f32, ly: f32) -> Vec<Primitive> {
    let mut prims = Vec::new();
    storage(rng, lx, ly, &mut prims);
    desk(rng, lx, &mut prims);
    sofa(rng, lx, ly, &mut prims);
    plant(rng, lx, &mut prims);
    prims
}

/// A shelf against the far wall and a cabinet against the near one.
fn storage(rng: &mut impl Rng, lx: f32, ly: f32, prims: &mut Vec<Primitive>) {
    let shelf_x = rng.random_range(0.3..(lx - 1.8));
    prims.push(aabox(
        [shelf_x, ly - 0.45, 0.0],
        [shelf_x + 1.5, ly, 2.0],
        Material::Planks {
            wood: colour(rng),
            width_m: 0.35,
            seed: rng.random(),
        },
    ));
    let cab_y = rng.random_range(0.3..(ly - 1.5));
    prims.push(aabox(
        [0.0, cab_y, 0.0],
        [0.6, cab_y + 1.2, 0.9],
        Material::Noise {
            a: colour(rng),
            b: colour(rng),
            freq: 5.0,
            seed: rng.random(),
        },
    ));
}

/// A desk on four legs against a wall, with a screen on it.
fn desk(rng: &mut impl Rng, lx: f32, prims: &mut Vec<Primitive>) {
    let desk_x = rng.random_range(0.3..(lx - 1.6));
    prims.push(aabox(
        [desk_x, 0.0, 0.72],
        [desk_x + 1.4, 0.75, 0.77],
        Material::Planks {
            wood: [0.6, 0.45, 0.3],
            width_m: 0.2,
            seed: rng.random(),
        },
    ));
    for (dx, dy) in [(0.05f32, 0.05f32), (1.3, 0.05), (0.05, 0.65), (1.3, 0.65)] {
        prims.push(Primitive {
            shape: Shape::Cylinder {
                x: desk_x + dx,
                y: dy,
                r: 0.03,
                z0: 0.0,
                z1: 0.72,
            },
            material: Material::Solid {
                rgb: [0.2, 0.2, 0.2],
            },
        });
    }
    prims.push(aabox(
        [desk_x + 0.3, 0.1, 0.77],
        [desk_x + 0.9, 0.15, 1.15],
        Material::Poster { seed: rng.random() },
    ));
}

/// A sofa (seat and back) against a wall.
fn sofa(rng: &mut impl Rng, lx: f32, ly: f32, prims: &mut Vec<Primitive>) {
    let sofa_y = rng.random_range(0.3..(ly - 2.2));
    let fabric = colour(rng);
    prims.push(aabox(
        [lx - 0.9, sofa_y, 0.0],
        [lx, sofa_y + 2.0, 0.45],
        Material::Noise {
            a: fabric,
            b: [fabric[0] * 0.6, fabric[1] * 0.6, fabric[2] * 0.6],
            freq: 8.0,
            seed: rng.random(),
        },
    ));
    prims.push(aabox(
        [lx - 0.25, sofa_y, 0.45],
        [lx, sofa_y + 2.0, 0.9],
        Material::Noise {
            a: fabric,
            b: [fabric[0] * 0.5, fabric[1] * 0.5, fabric[2] * 0.5],
            freq: 8.0,
            seed: rng.random(),
        },
    ));
}

/// A potted plant.
fn plant(rng: &mut impl Rng, lx: f32, prims: &mut Vec<Primitive>) {
    let (px, py) = (rng.random_range(0.4..(lx - 0.4)), 0.35f32);
    prims.push(Primitive {
        shape: Shape::Cylinder {
            x: px,
            y: py,
            r: 0.2,
            z0: 0.0,
            z1: 0.4,
        },
        material: Material::Noise {
            a: [0.5, 0.25, 0.15],
            b: [0.7, 0.4, 0.25],
            freq: 6.0,
            seed: rng.random(),
        },
    });
    prims.push(Primitive {
        shape: Shape::Sphere {
            c: [px, py, 0.8],
            r: 0.4,
        },
        material: Material::Noise {
            a: [0.05, 0.25, 0.05],
            b: [0.3, 0.55, 0.2],
            freq: 10.0,
            seed: rng.random(),
        },
    });
}

/// A rug in the middle of the floor.
fn rug(rng: &mut impl Rng, lx: f32, ly: f32) -> Primitive {
    // A rug in the middle of the floor.
    let rug = Material::Pattern {
        a: colour(rng),
        b: colour(rng),
        period_m: 0.25,
        tiles: true,
        seed: rng.random(),
    };
    aabox([lx * 0.3, ly * 0.3, 0.0], [lx * 0.7, ly * 0.7, 0.01], rug)
}

/// A wall's material: noise, stripes or tiles in a random pale colour.
fn wall_material(rng: &mut dyn rand::RngCore, seed: u32) -> Material {
    let a = [
        rng.random_range(0.5..0.9),
        rng.random_range(0.5..0.9),
        rng.random_range(0.5..0.9),
    ];
    let b = [a[0] * 0.7, a[1] * 0.7, a[2] * 0.75];
    match rng.random_range(0..3) {
        0 => Material::Pattern {
            a,
            b,
            period_m: rng.random_range(0.08..0.25),
            tiles: false,
            seed,
        },
        1 => Material::Pattern {
            a,
            b,
            period_m: rng.random_range(0.2..0.4),
            tiles: true,
            seed,
        },
        _ => Material::Noise {
            a: b,
            b: a,
            freq: rng.random_range(2.0..6.0),
            seed,
        },
    }
}
