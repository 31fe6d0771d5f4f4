// The same link settings as crates/model (libtorch rpath, CUDA backend): the tables read
// model types, so the tests of this crate link libtorch too.
include!("../model/build.rs");
