//! The scenario file format (CONTRACTS §1): parsed strictly (unknown keys are
//! errors naming the key).
