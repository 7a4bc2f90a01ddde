//! Certificates: analytic sets of initial states from which a controller is
//! proven (or decided) to work, to compare against simulated basins.

pub mod chained;
