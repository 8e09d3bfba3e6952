//! `[apa]`: the settings of Approaching-Phase Augmentation (paper §IV) for `vla augment`: how
//! many demos per tail task, which head demos the approach segments come from, how the grafted
//! rollouts are rendered, where the approach ends (Step 1) and which grafts count as disturbed
//! (Step 2). Its output directory is `data.augmented`.
use serde::{Deserialize, Serialize};

/// `[apa]`: Approaching-Phase Augmentation (paper §IV), used by `vla augment`; its output
/// directory is `data.augmented`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ApaSection {
    /// Augmented demos per tail task (paper: 3 / 6 / 9; best 6).
    pub n_aug: usize,
    /// Seed of the head-pool selection and of the pairing of head segments with tail tasks.
    pub seed: u64,
    /// Head demos to draw segments from (0 = every head demo of the training set).
    pub head_pool: usize,
    /// Render size of the grafted rollouts (match the datagen size).
    pub image_size: usize,
    pub fast_render: bool,
    /// The lean render profile (implies fast render); match the head data's profile.
    pub lean_render: bool,
    pub workers: usize,
    /// Step 1: where the approach ends — the first closing gripper command (`gripper_action`) or
    /// the first step from which the fingers close for 3 steps by more than `qpos_min_drop` m
    /// (`gripper_qpos`).
    pub cut: ApaCut,
    pub qpos_min_drop: f64,
    /// Step 2: a graft whose object moves more than `disturbance_m` before the segment ends is
    /// cut before that (`cut`, if it still ends near the object) or dropped (`drop`).
    pub disturbance: data::apa::DisturbanceRule,
    pub disturbance_m: f64,
    /// Also a disturbance: the end effector leaving the source demo's path by more than this (m;
    /// contact deflects the robot; 0 = off, e.g. for demos that do not replay exactly).
    pub path_deviation_m: f64,
    /// Head segments tried per tail task before giving up on n_aug (0 = the whole pool).
    pub max_tries: usize,
}

/// How `vla augment` finds the end of a head demo's approach phase (paper §IV Step 1).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum ApaCut {
    GripperAction,
    GripperQpos,
}

impl Default for ApaSection {
    fn default() -> Self {
        Self {
            n_aug: 6,
            seed: 0,
            head_pool: 0,
            image_size: 128,
            fast_render: false,
            lean_render: false,
            workers: 2,
            cut: ApaCut::GripperAction,
            qpos_min_drop: 5e-3,
            disturbance: data::apa::DisturbanceRule::Cut,
            disturbance_m: 1e-3,
            path_deviation_m: 1e-3,
            max_tries: 0,
        }
    }
}
