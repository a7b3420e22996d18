//! Host cost of the IQ operations and of the ledger, so a change to the tick
//! path shows its price: `cargo bench --bench iq_ops`.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use drivebench::cpu::{CostTable, Cpu, Op};
use drivebench::q::I14Q18;

const N: usize = 1024;

fn operands() -> Vec<(I14Q18, I14Q18)> {
    // a fixed LCG: the same operands on every run
    let mut s: u32 = 0x1234_5678;
    let mut next = || {
        s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        s as i32 >> 6
    };
    (0..N)
        .map(|_| (I14Q18::from_raw(next()), I14Q18::from_raw(next() | 1)))
        .collect()
}

fn iq_ops(c: &mut Criterion) {
    let xs = operands();
    let mut g = c.benchmark_group("iq");
    g.throughput(Throughput::Elements(N as u64));
    macro_rules! bench {
        ($name:literal, |$a:ident, $b:ident| $e:expr) => {
            g.bench_function($name, |bench| {
                bench.iter(|| {
                    let mut acc = 0i32;
                    for &($a, $b) in black_box(&xs) {
                        acc = acc.wrapping_add($e.value.raw());
                    }
                    acc
                })
            });
        };
    }
    bench!("mpy", |a, b| a.mpy(b));
    bench!("rmpy", |a, b| a.rmpy(b));
    bench!("rsmpy", |a, b| a.rsmpy(b));
    bench!("div", |a, b| a.div(b));
    bench!("sqrt", |a, _b| a.sqrt());
    bench!("add", |a, b| a.add(b));
    g.finish();
}

fn ledger(c: &mut Criterion) {
    let xs = operands();
    let costs = CostTable::shipped();
    let mut g = c.benchmark_group("cpu");
    g.throughput(Throughput::Elements(N as u64));
    // the same multiply-accumulate, plain and through the ledger
    g.bench_function("mac_plain", |bench| {
        bench.iter(|| {
            let mut acc = I14Q18::ZERO;
            for &(a, b) in black_box(&xs) {
                acc = acc.wrapping_add(a.mpy(b).value);
            }
            acc
        })
    });
    g.bench_function("mac_ledger", |bench| {
        bench.iter_batched_ref(
            || {
                let mut cpu = Cpu::new(&costs);
                let block = cpu.register_block("mac");
                (cpu, block)
            },
            |(cpu, block)| {
                cpu.block(*block, |cpu| {
                    let mut acc = I14Q18::ZERO;
                    for &(a, b) in black_box(&xs) {
                        let p = cpu.mpy(a, b);
                        acc = cpu.add(acc, p);
                    }
                    acc
                })
            },
            BatchSize::SmallInput,
        )
    });
    g.bench_function("charge", |bench| {
        bench.iter_batched_ref(
            || Cpu::new(&costs),
            |cpu| {
                for _ in 0..N {
                    cpu.charge(black_box(Op::Load));
                }
            },
            BatchSize::SmallInput,
        )
    });
    g.finish();
}

criterion_group!(benches, iq_ops, ledger);
criterion_main!(benches);
