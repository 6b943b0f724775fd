//! The benches' clocks: criterion's wall time, or with `BB8_BENCH_CLOCK=thread_cpu`
//! (Linux) the CPU time of the benchmarking thread (`CLOCK_THREAD_CPUTIME_ID`), so that
//! on a machine shared with other jobs their time does not count (their cache traffic
//! still does). Included by the benches with `#[path = "clock.rs"] mod clock;`.

use criterion::measurement::{Measurement, ValueFormatter};
use criterion::Throughput;

/// Whether `BB8_BENCH_CLOCK=thread_cpu` asks for the thread's CPU time.
pub fn thread_cpu_requested() -> bool {
    std::env::var("BB8_BENCH_CLOCK").is_ok_and(|v| v == "thread_cpu")
}

/// Defines `main`: runs `$bench(&mut criterion, group)` for the clock the
/// environment asks for, with criterion set up by `$config` (both generic
/// over the measurement). With the thread CPU clock the group is named
/// `{group}_cpu`, so the two kinds of numbers never mix in target/criterion.
macro_rules! clocked_main {
    ($group:literal, $bench:ident, $config:ident) => {
        fn main() {
            if $crate::clock::thread_cpu_requested() {
                let mut c = $config(
                    criterion::Criterion::default().with_measurement($crate::clock::ThreadCpuTime),
                );
                $bench(&mut c, concat!($group, "_cpu"));
                c.final_summary();
            } else {
                let mut c = $config(criterion::Criterion::default());
                $bench(&mut c, $group);
                c.final_summary();
            }
        }
    };
}

/// CPU time of the calling thread \[ns\] (`CLOCK_THREAD_CPUTIME_ID`).
#[cfg(target_os = "linux")]
fn thread_cpu_ns() -> u64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::ThreadCPUTime);
    t.tv_sec as u64 * 1_000_000_000 + t.tv_nsec as u64
}

#[cfg(not(target_os = "linux"))]
fn thread_cpu_ns() -> u64 {
    panic!("BB8_BENCH_CLOCK=thread_cpu is implemented for Linux only")
}

/// Criterion measurement: CPU time of the benchmarking thread.
pub struct ThreadCpuTime;

/// Formats nanoseconds as criterion's wall-time formatter does.
struct NanosFormatter;

impl ValueFormatter for NanosFormatter {
    fn scale_values(&self, typical_ns: f64, values: &mut [f64]) -> &'static str {
        let (factor, unit) = match typical_ns {
            t if t < 1e3 => (1.0, "ns"),
            t if t < 1e6 => (1e-3, "µs"),
            t if t < 1e9 => (1e-6, "ms"),
            _ => (1e-9, "s"),
        };
        values.iter_mut().for_each(|v| *v *= factor);
        unit
    }

    fn scale_throughputs(
        &self,
        _typical_ns: f64,
        _throughput: &Throughput,
        values: &mut [f64],
    ) -> &'static str {
        // No throughput is set on these benches; report per-second rates.
        values.iter_mut().for_each(|v| *v = 1e9 / *v);
        "1/s"
    }

    fn scale_for_machines(&self, _values: &mut [f64]) -> &'static str {
        "ns"
    }
}

impl Measurement for ThreadCpuTime {
    type Intermediate = u64;
    type Value = u64;

    fn start(&self) -> u64 {
        thread_cpu_ns()
    }

    fn end(&self, start: u64) -> u64 {
        thread_cpu_ns() - start
    }

    fn add(&self, a: &u64, b: &u64) -> u64 {
        a + b
    }

    fn zero(&self) -> u64 {
        0
    }

    fn to_f64(&self, ns: &u64) -> f64 {
        *ns as f64
    }

    fn formatter(&self) -> &dyn ValueFormatter {
        &NanosFormatter
    }
}
