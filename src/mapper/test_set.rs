//! The mapper test set (docs/MAPPER.md): twin recordings made with reserved seeds that no
//! training or tuning run may read, so that the numbers claimed on them cannot have been tuned
//! to. `train-mapper` refuses a recording with a reserved seed.

use crate::record::paired::PairedInfo;

/// Seeds reserved for mapper test recordings (the set in docs/MAPPER.md uses 9001–9003 for
/// random-waypoint excitation and 9101 for task excitation).
pub const TEST_SEEDS: std::ops::RangeInclusive<u64> = 9000..=9999;

/// Why a recording may not be trained on, if it is a test recording: a twin recording whose
/// seed is reserved (real recordings carry no such seed and are never refused).
pub fn test_set_clash(info: &PairedInfo) -> Option<String> {
    (info.hardware == "twin" && TEST_SEEDS.contains(&info.seed)).then(|| {
        format!(
            "recorded with seed {}, reserved for the mapper test set ({}..={}, docs/MAPPER.md); \
             training or tuning on it would void the test set",
            info.seed,
            TEST_SEEDS.start(),
            TEST_SEEDS.end()
        )
    })
}
