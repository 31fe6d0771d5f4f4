pub mod bench;
pub mod demo;
pub mod overlap;
pub mod synth;
