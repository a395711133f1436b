//! The machine a figure is measured on, as reports name it.

/// The processor's model name and the vector extension the kernels use on it (`LANTERN_SIMD`
/// narrows it).
pub fn cpu_description() -> String {
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|text| {
            text.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string());
    format!("{model} ({})", vector_extension())
}

fn vector_extension() -> &'static str {
    match lantern_model::simd::simd_level() {
        lantern_model::simd::SimdLevel::Avx512 => "AVX-512",
        lantern_model::simd::SimdLevel::Avx2 => "AVX2 + FMA",
        lantern_model::simd::SimdLevel::Baseline => "no AVX2",
    }
}
