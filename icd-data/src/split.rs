//! Chunk splits: the paper's three-chunk protocol, test sequences by name, TOML split files.
