//! Formats and datasets: the LIBERO / robomimic HDF5 layout ([`format`]), the task registry
//! ([`tasks`], [`task_set`]: the paper's Table 1 and appendix), dataset construction ([`construct`]:
//! the truncated-Pareto long tail, head / tail split, §III-B), sampling streams ([`stream`]:
//! natural, re-sampled Eq. 2, APA), normalization statistics ([`stats`]), the training set and
//! batch loader ([`training_set`], [`loader`], with training augmentation in [`augment`]), APA
//! instruction formatting ([`instruction`], §IV) and APA's pure parts ([`apa`]), and the
//! phase-wise failure analysis ([`analysis`]: the approach rule, Eq. 3-6, head/tail groups,
//! §III-D).
pub mod analysis;
pub mod apa;
pub mod augment;
pub mod chunk_starts;
pub mod construct;
pub mod epoch_order;
pub mod error;
pub mod format;
pub mod hash;
pub mod holdout;
pub mod instruction;
pub mod json_io;
pub mod lerobot;
pub mod loader;
pub mod source;
pub mod stats;
pub mod stream;
pub mod task_set;
pub mod tasks;
pub mod training_set;
