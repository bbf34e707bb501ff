"""Stage camera tracking: floor calibration, dancer detection and tracking, planned-versus-tracked comparison."""
