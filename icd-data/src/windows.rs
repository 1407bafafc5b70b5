//! One-second IMU windows with ground-truth displacement and velocities; normalisation statistics.
