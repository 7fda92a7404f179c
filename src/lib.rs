#![doc = include_str!("../README.md")]
#![warn(missing_docs)]
#![deny(unused_results)]

pub mod geometry;
