pub mod bench;
pub mod collect;
pub mod dataset;
