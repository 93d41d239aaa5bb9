//! The seed's vanilla NeRF: positional encoding (`field`), one network (`network`) as two
//! generated MLPs, stratified samples, trained in chunks by `learner` on the parts every model
//! shares.

pub mod config;
#[doc(hidden)]
pub mod field;
#[doc(hidden)]
pub mod learner;
#[doc(hidden)]
pub mod network;
// The whole step on the CPU in the seed's original terms, for the tests.
#[cfg(feature = "internals")]
pub mod reference;

pub use config::*;
