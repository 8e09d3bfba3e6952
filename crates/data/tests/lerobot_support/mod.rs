//! Shared by the LeRobot tests: deterministic episodes (frames whose pixels encode camera,
//! episode, step and position, so a flipped, swapped or shifted frame is caught), and writing
//! them as a LeRobot dataset with our writer.
#![allow(dead_code)]

use std::path::Path;

use data::format::Image;
use data::lerobot::writer::{EpisodeIn, Writer};

pub const H: usize = 24;
pub const W: usize = 40;
pub const TASKS: [&str; 2] = [
    "pick up the black bowl next to the plate and place it on the plate",
    "pick up the ketchup and place it in the basket",
];

pub fn pixel(cam: usize, ep: usize, t: usize, y: usize, x: usize, c: usize) -> u8 {
    ((y * 7 + x * 3 + c * 50 + ep * 13 + t * 5 + cam * 101) % 256) as u8
}

pub fn frame(cam: usize, ep: usize, t: usize) -> Image {
    let mut data = Vec::with_capacity(H * W * 3);
    for y in 0..H {
        for x in 0..W {
            for c in 0..3 {
                data.push(pixel(cam, ep, t, y, x, c));
            }
        }
    }
    Image::new(H, W, data).unwrap()
}

pub fn action(ep: usize, t: usize, j: usize) -> f32 {
    (ep as f32) * 0.5 + (t as f32) * 0.01 - (j as f32) * 0.1
}

pub fn state(ep: usize, t: usize, j: usize) -> f32 {
    (ep as f32) - (t as f32) * 0.02 + (j as f32) * 0.3
}

pub fn len(ep: usize) -> usize {
    3 + ep
}

/// Episodes 0..n, alternating the two tasks.
pub fn write(out: &Path, n: usize) {
    let mut w = Writer::create(out, 20.0, (H, W), true).unwrap();
    for ep in 0..n {
        let t_len = len(ep);
        let av: Vec<Image> = (0..t_len).map(|t| frame(0, ep, t)).collect();
        let wr: Vec<Image> = (0..t_len).map(|t| frame(1, ep, t)).collect();
        let states: Vec<[f32; 8]> = (0..t_len).map(|t| std::array::from_fn(|j| state(ep, t, j))).collect();
        let actions: Vec<[f32; 7]> = (0..t_len).map(|t| std::array::from_fn(|j| action(ep, t, j))).collect();
        w.add_episode(&EpisodeIn {
            task: TASKS[ep % 2],
            agentview: &av,
            wrist: Some(&wr),
            states: &states,
            actions: &actions,
        })
        .unwrap();
    }
    w.finish().unwrap();
}
