//! Loading sequence directories and datasets (a directory of sequence directories).
