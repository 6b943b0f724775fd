//! # bb8-train
//!
//! Training for bb8's nets (paper §3): the losses of Eq. 1, 4 and 5 and the
//! classifier's cross-entropy, a resumable AdamW, learning-rate schedules,
//! checkpoints, the loops that train each net on synthetic batches, and the
//! candidate verifier's fit and net.
#![warn(missing_docs)]

pub mod batches;
pub mod checkpoint;
pub mod direct;
pub mod init;
pub mod losses;
pub mod meshes;
pub mod optim;
pub mod recipe;
pub mod trainer;
pub mod verifier;
pub mod verifier_net;
pub mod warm;
