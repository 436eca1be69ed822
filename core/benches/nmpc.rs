//! NMPC benchmark (being written).
fn main() {}
