//! The scheduler and the ledger: tasks land in the frames a DSP would run
//! them in, and every frame's total is the sum of its blocks and its tasks.

use drivebench::cpu::{BlockId, Budget, CostTable, Cpu, Firmware, Op, Scheduler, Task};
use drivebench::q::{Event, I14Q18};

/// A firmware that records when each task ran and charges a different,
/// known mix of operations in each, some of it in nested blocks.
struct Probe {
    fast: BlockId,
    predict: BlockId,
    correct: BlockId,
    divide: BlockId,
    runs: Vec<(u64, Task, u8)>,
}

impl Probe {
    fn new(cpu: &mut Cpu) -> Probe {
        Probe {
            fast: cpu.register_block("torque.update"),
            predict: cpu.register_block("kf.predict"),
            correct: cpu.register_block("kf.correct"),
            divide: cpu.register_block("rls.divide"),
            runs: Vec::new(),
        }
    }
}

impl Firmware<Cpu> for Probe {
    fn fast(&mut self, cpu: &mut Cpu, slot: u8) {
        self.runs.push((cpu.frame_index(), Task::Fast, slot));
        cpu.block(self.fast, |cpu| {
            cpu.charge(Op::Load);
            cpu.charge(Op::Store);
        });
    }

    fn estimator(&mut self, cpu: &mut Cpu) {
        self.runs.push((cpu.frame_index(), Task::Estimator, 0));
        let x = I14Q18::from_raw(12345);
        cpu.block(self.predict, |cpu| {
            let y = cpu.mpy(x, x);
            let _ = cpu.add(y, x);
        });
    }

    fn slow(&mut self, cpu: &mut Cpu) {
        self.runs.push((cpu.frame_index(), Task::Slow, 0));
        let x = I14Q18::from_raw(777);
        cpu.block(self.correct, |cpu| {
            cpu.charge_n(Op::Load, 3);
            // a called divide nested inside the correction block
            let d = cpu.call(self.divide, |cpu| cpu.div(x, I14Q18::ZERO));
            let _ = cpu.sqrt(d);
        });
    }
}

fn run(frames: u64) -> (Cpu, Probe, Vec<drivebench::cpu::FrameSummary>) {
    let costs = CostTable::shipped();
    let mut cpu = Cpu::new(&costs);
    let mut fw = Probe::new(&mut cpu);
    let mut sched = Scheduler::new(Budget::THESIS);
    let summaries = (0..frames)
        .map(|_| sched.run_frame(&mut cpu, &mut fw))
        .collect();
    (cpu, fw, summaries)
}

#[test]
fn slow_task_in_one_frame_of_five_and_fast_task_eight_times_per_frame() {
    let (_, fw, _) = run(25);
    for frame in 0..25u64 {
        let fast: Vec<u8> = fw
            .runs
            .iter()
            .filter(|r| r.0 == frame && r.1 == Task::Fast)
            .map(|r| r.2)
            .collect();
        assert_eq!(fast, (0..8).collect::<Vec<u8>>(), "frame {frame}");
        let est = fw
            .runs
            .iter()
            .filter(|r| r.0 == frame && r.1 == Task::Estimator)
            .count();
        assert_eq!(est, 1, "frame {frame}");
        let slow = fw
            .runs
            .iter()
            .filter(|r| r.0 == frame && r.1 == Task::Slow)
            .count();
        assert_eq!(slow, usize::from(frame % 5 == 0), "frame {frame}");
    }
    // the documented order: fast slot 0, 1 ms, 5 ms, fast slots 1..7
    let order: Vec<(Task, u8)> = fw
        .runs
        .iter()
        .filter(|r| r.0 == 0)
        .map(|r| (r.1, r.2))
        .collect();
    assert_eq!(
        &order[..4],
        &[
            (Task::Fast, 0),
            (Task::Estimator, 0),
            (Task::Slow, 0),
            (Task::Fast, 1)
        ]
    );
}

#[test]
fn slow_task_phase_moves_it() {
    let costs = CostTable::shipped();
    let mut cpu = Cpu::new(&costs);
    let mut fw = Probe::new(&mut cpu);
    let mut sched = Scheduler::new(Budget::THESIS).with_slow_phase(3);
    for _ in 0..10 {
        sched.run_frame(&mut cpu, &mut fw);
    }
    let slow: Vec<u64> = fw
        .runs
        .iter()
        .filter(|r| r.1 == Task::Slow)
        .map(|r| r.0)
        .collect();
    assert_eq!(slow, vec![3, 8]);
}

#[test]
fn frame_totals_are_the_sum_of_blocks_and_of_tasks() {
    let c = CostTable::shipped();
    let (cpu, fw, frames) = run(10);
    let fast = 8 * (c.cycles(Op::Load) + c.cycles(Op::Store));
    let est = c.cycles(Op::IqMpy) + c.cycles(Op::Add);
    let slow = 3 * c.cycles(Op::Load)
        + c.cycles(Op::Call)
        + c.cycles(Op::IqDivByZero)
        + c.cycles(Op::Return)
        + c.cycles(Op::IqSqrt);
    for f in &frames {
        let expected_slow = if f.index % 5 == 0 { slow } else { 0 };
        assert_eq!(f.by_task, [fast, est, expected_slow], "frame {}", f.index);
        assert_eq!(f.cycles, f.by_task.iter().sum::<u32>());
        assert_eq!(f.cycles, fast + est + expected_slow);
    }
    // over the run, the blocks add up to the frames
    let ledger = cpu.ledger();
    let block_sum: u64 = ledger.blocks().map(|(_, _, s)| s.cycles).sum();
    let frame_sum: u64 = frames.iter().map(|f| f.cycles as u64).sum();
    assert_eq!(block_sum, frame_sum);
    assert_eq!(ledger.frames().total_cycles, frame_sum);
    // nested blocks are exclusive: the divide is not also charged to kf.correct
    let stats = |id| ledger.blocks().find(|(b, _, _)| *b == id).unwrap().2;
    let divide = c.cycles(Op::Call) + c.cycles(Op::IqDivByZero) + c.cycles(Op::Return);
    assert_eq!(stats(fw.divide).cycles, 2 * divide as u64);
    assert_eq!(stats(fw.correct).cycles, 2 * (slow - divide) as u64);
    assert_eq!(stats(fw.correct).calls, 2);
    assert_eq!(stats(fw.fast).calls, 80);
    assert_eq!(stats(BlockId::UNATTRIBUTED).cycles, 0);
    // the worst frame is a 5 ms frame and its composition is kept
    let worst = ledger.frames().worst.unwrap();
    assert_eq!(worst.index, 0);
    assert_eq!(ledger.frames().worst_by_block[fw.divide.index()], divide);
    let cycles = ledger.cycle_histogram().unwrap();
    assert_eq!(cycles.frames(), 10);
    assert_eq!(cycles.max(), Some(worst.cycles));
    let counted: u64 = cycles.iter().map(|(c, n)| c as u64 * n).sum();
    assert_eq!(counted, frame_sum);
}

#[test]
fn budget_is_checked_per_frame() {
    let costs = CostTable::shipped();
    let mut cpu = Cpu::new(&costs);
    let mut fw = Probe::new(&mut cpu);
    // a budget below the 5 ms frame's cost but above the others'
    let mut sched = Scheduler::new(Budget::new(100_000_000, 100).unwrap());
    let frames: Vec<_> = (0..5).map(|_| sched.run_frame(&mut cpu, &mut fw)).collect();
    assert!(frames[0].over_budget(), "{:?}", frames[0]);
    assert!(frames[1..].iter().all(|f| !f.over_budget()), "{frames:?}");
    assert_eq!(cpu.ledger().frames().over_budget, 1);
}

#[test]
fn budget_validation() {
    assert!(Budget::new(0, 2200).is_err());
    assert!(Budget::new(100_000_000, 0).is_err());
    assert!(Budget::new(1_000_000, 2200).is_err()); // more than a 1 ms frame at 1 MHz
    assert_eq!(
        Budget::from_ns(100_000_000, 22_000).unwrap(),
        Budget::THESIS
    );
    assert_eq!(
        Budget::from_ns(150_000_000, 22_000)
            .unwrap()
            .cycles_per_frame,
        3300
    );
}

#[test]
fn events_are_attributed_to_op_block_and_frame() {
    let (cpu, fw, _) = run(7);
    let ev = cpu.events();
    // one divide by zero in each of the two 5 ms frames (0 and 5)
    assert_eq!(ev.count_by_op(Op::IqDivByZero, Event::Saturate), 2);
    assert_eq!(ev.count_by_block(fw.divide, Event::Saturate), 2);
    assert_eq!(ev.count_by_block(fw.correct, Event::Saturate), 0);
    let frames: Vec<u64> = ev.log().iter().map(|r| r.frame).collect();
    assert_eq!(frames, vec![0, 5]);
    assert!(ev
        .log()
        .iter()
        .all(|r| r.task == Task::Slow && r.block == fw.divide));
    assert_eq!(ev.total(), 2);
}

/// The ledger of `f` run on a fresh CPU in one closed frame: per block
/// (cycles, calls, dearest call), the frame's summary and the event log.
fn ledger_of(f: impl FnOnce(&mut Cpu, BlockId, BlockId)) -> (Vec<(u64, u64, u32)>, String) {
    let mut cpu = Cpu::new(&CostTable::shipped());
    let (outer, inner) = (cpu.register_block("outer"), cpu.register_block("inner"));
    cpu.ledger_mut().forget_history();
    f(&mut cpu, outer, inner);
    drivebench::cpu::Arith::end_frame(&mut cpu, 2200);
    let blocks = cpu
        .ledger()
        .blocks()
        .map(|(_, _, s)| (s.cycles, s.calls, s.max_call))
        .collect();
    let frames = format!("{:?} {:?}", cpu.ledger().frames(), cpu.events().log());
    (blocks, frames)
}

/// `Cpu::block_each` (one ledger entry for calls run back to back) gives
/// the cycles, calls, dearest call and events of one `Cpu::block` per call,
/// with calls of unequal cost and a block nested in some.
#[test]
fn block_each_is_one_block_per_call() {
    let body = |cpu: &mut Cpu, inner: BlockId, i: u8| {
        cpu.charge_n(Op::Load, 1 + i as u32 % 3);
        if i % 2 == 1 {
            cpu.block(inner, |cpu| {
                // a wrap, counted in the inner block
                let _ = cpu.add(I14Q18::MAX, I14Q18::from_raw(i as i32));
            });
        }
        cpu.charge(Op::Store);
    };
    let each =
        ledger_of(|cpu, outer, inner| cpu.block_each(outer, 1..8, |cpu, i| body(cpu, inner, i)));
    let one_by_one = ledger_of(|cpu, outer, inner| {
        for i in 1..8 {
            cpu.block(outer, |cpu| body(cpu, inner, i));
        }
    });
    assert_eq!(each, one_by_one);
    assert_eq!(each.0[1].1, 7, "seven calls of the outer block");
}

/// `Cpu::mat_vec` (the matrix charged once) gives the values, cycles and
/// events of one `Cpu::dot` per row, zero rows and wrapping rows included.
#[test]
fn mat_vec_is_one_dot_per_row() {
    let q = I14Q18::from_raw;
    let m = [
        [q(262144), q(0), q(-3000)],
        [q(0); 3],
        [q(i32::MAX), q(i32::MAX), q(5)],
        [q(1), q(0), q(0)],
    ];
    let x = [q(8_000_000), q(i32::MAX), q(-7)];
    let mut rows = [q(0); 4];
    let per_row = ledger_of(|cpu, outer, _| {
        cpu.block(outer, |cpu| {
            for (r, row) in rows.iter_mut().zip(&m) {
                *r = cpu.dot(row, &x);
            }
        })
    });
    let mut y = [q(0); 4];
    let once = ledger_of(|cpu, outer, _| cpu.block(outer, |cpu| y = cpu.mat_vec(&m, &x)));
    assert_eq!(y, rows);
    assert_eq!(once, per_row);
    assert!(
        once.1.contains("Wrap"),
        "the wrapping row's events are logged"
    );
}
