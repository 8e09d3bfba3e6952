//! The machine label every timings line carries, e.g. "AMD EPYC, 2 CPUs, avx2, 2.0 GHz": the
//! CPU model, the CPU count, the widest SIMD level gemm can use and the clock, read from
//! `/proc/cpuinfo` the way the experiment scripts' own step machinery read them, so the
//! campaign's lines and those of older logs (docs/results/ltdata/timings.jsonl) name one machine
//! alike. The same step's wall time differs by up to ~2.5x
//! between machines of one kind (docs/measured.md): a time means something only beside its
//! machine.

/// The label from the text of `/proc/cpuinfo` and the CPU count.
pub fn label(cpuinfo: &str, cpus: usize) -> String {
    let field = |k: &str| {
        cpuinfo
            .lines()
            .find(|l| l.split(':').next().is_some_and(|h| h.trim() == k))
            .and_then(|l| l.split_once(':'))
            .map(|(_, v)| v.trim().to_string())
    };
    let model = field("model name").map(|m| m.replace(['"', '\\'], "")).filter(|m| !m.is_empty());
    let flags = field("flags").unwrap_or_default();
    let has = |f: &str| flags.split_whitespace().any(|x| x == f);
    let simd = if has("avx512f") {
        "avx512f"
    } else if has("avx2") {
        "avx2"
    } else {
        "no-avx2"
    };
    let mut s = format!("{}, {cpus} CPUs, {simd}", model.as_deref().unwrap_or("unknown CPU"));
    if let Some(mhz) = field("cpu MHz").and_then(|m| m.parse::<f64>().ok()) {
        s += &format!(", {:.1} GHz", mhz / 1000.0);
    }
    s
}

/// This machine's label.
pub fn this_machine() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    label(&info, std::thread::available_parallelism().map_or(1, |n| n.get()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_label_names_model_count_simd_and_clock() {
        let info = "processor\t: 0\nmodel name\t: AMD EPYC\ncpu MHz\t\t: 1996.250\nflags\t\t: fpu sse avx2 fma\n";
        assert_eq!(label(info, 2), "AMD EPYC, 2 CPUs, avx2, 2.0 GHz");
        let info = "model name : Intel Xeon\nflags : avx2 avx512f\n";
        assert_eq!(label(info, 4), "Intel Xeon, 4 CPUs, avx512f");
        assert_eq!(label("", 1), "unknown CPU, 1 CPUs, no-avx2");
    }
}
