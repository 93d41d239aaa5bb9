//! The examples live in `examples/*.rs`; run one with
//! `cargo run --release -p wgnerf-examples --example hello_nerf`.
