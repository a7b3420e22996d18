//! The task scheduler: 125 µs, 1 ms and 5 ms tasks run as the F2811 firmware
//! runs them (§1.4.2, §6.2.5), each 1 ms frame closed against its budget.
//!
//! ## Order within a 1 ms frame `k`
//!
//! The firmware has one timer tick every 125 µs. Its interrupt runs the
//! current loop and the torque-demand update (the *fast* task); it has the
//! highest priority and takes the same place in every frame. The estimator
//! runs once per millisecond and the 5 ms work (Hall speed, KF correction,
//! RLS, speed loop) every fifth millisecond, at lower priority, rate-monotonic
//! (the faster task first). The emulated order is therefore:
//!
//! 1. fast task, slot 0 (at `k` ms);
//! 2. the 1 ms task (KF prediction, applying the pending fifth of the last
//!    correction);
//! 3. the 5 ms task, when `k % 5 == phase` (default phase 0);
//! 4. fast task, slots 1 to 7 (at `k` ms + 125 µs … + 875 µs).
//!
//! On the DSP the fast interrupts pre-empt the slower tasks, but the
//! emulation gives the same results: the fast task only writes the torque
//! demand that the 1 ms task reads at its start, which slot 0 has written.
//! Every cycle of every task is charged to frame `k`, so a frame's total is
//! the sum of its blocks.

use super::arith::Arith;
use super::ledger::FrameSummary;
pub use super::task::Task;
use super::Cpu;

/// Fast-task slots per 1 ms frame.
pub const FAST_SLOTS_PER_FRAME: u8 = 8;
/// Frames per slow (5 ms) task.
pub const FRAMES_PER_SLOW_TASK: u64 = 5;

/// The firmware the scheduler runs: one method per task rate, on any
/// [`Arith`] (the emulated [`Cpu`], or the plain and f64 references).
pub trait Firmware<A: Arith> {
    /// The 125 µs task; `slot` is 0..8 within the frame.
    fn fast(&mut self, ar: &mut A, slot: u8);
    /// The 125 µs task's `slots`, back to back: by default one
    /// [`Firmware::fast`] each.
    fn fast_slots(&mut self, ar: &mut A, slots: core::ops::Range<u8>) {
        for slot in slots {
            self.fast(ar, slot);
        }
    }
    /// The 1 ms task.
    fn estimator(&mut self, ar: &mut A);
    /// The 5 ms task.
    fn slow(&mut self, ar: &mut A);
}

/// Clock and frame budget.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Budget {
    /// CPU clock, Hz.
    pub clock_hz: u32,
    /// Cycles allowed per 1 ms frame.
    pub cycles_per_frame: u32,
}

/// Why a budget is not usable.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BudgetError {
    #[error("the CPU clock must be above 0 Hz")]
    ZeroClock,
    #[error("the frame budget must be above 0 cycles")]
    ZeroBudget,
    #[error("a budget of {cycles} cycles is more than the {clock_cycles} cycles of a 1 ms frame at this clock")]
    OverFrame { cycles: u64, clock_cycles: u64 },
}

impl Budget {
    /// The thesis budget: 22 µs of every 1 ms at 100 MHz, 2,200 cycles.
    pub const THESIS: Budget = Budget {
        clock_hz: 100_000_000,
        cycles_per_frame: 2_200,
    };

    /// A budget in cycles per frame at a clock, checked.
    pub fn new(clock_hz: u32, cycles_per_frame: u32) -> Result<Budget, BudgetError> {
        if clock_hz == 0 {
            return Err(BudgetError::ZeroClock);
        }
        if cycles_per_frame == 0 {
            return Err(BudgetError::ZeroBudget);
        }
        let clock_cycles = clock_hz as u64 / 1000;
        if cycles_per_frame as u64 > clock_cycles {
            return Err(BudgetError::OverFrame {
                cycles: cycles_per_frame as u64,
                clock_cycles,
            });
        }
        Ok(Budget {
            clock_hz,
            cycles_per_frame,
        })
    }

    /// A budget of `nanoseconds` per frame at `clock_hz`, rounded to whole
    /// cycles.
    pub fn from_ns(clock_hz: u32, nanoseconds: u32) -> Result<Budget, BudgetError> {
        if clock_hz == 0 {
            return Err(BudgetError::ZeroClock);
        }
        let cycles = (clock_hz as u64 * nanoseconds as u64 + 500_000_000) / 1_000_000_000;
        Budget::new(clock_hz, u32::try_from(cycles).unwrap_or(u32::MAX))
    }
}

impl Default for Budget {
    fn default() -> Budget {
        Budget::THESIS
    }
}

/// Runs frames of a [`Firmware`] in the order documented above.
#[derive(Debug, Clone)]
pub struct Scheduler {
    budget: Budget,
    slow_phase: u64,
}

impl Scheduler {
    /// A scheduler whose 5 ms task runs in frames `k` with `k % 5 == 0`.
    pub fn new(budget: Budget) -> Scheduler {
        Scheduler {
            budget,
            slow_phase: 0,
        }
    }

    /// Moves the 5 ms task to frames with `k % 5 == phase % 5`.
    pub fn with_slow_phase(mut self, phase: u64) -> Scheduler {
        self.slow_phase = phase % FRAMES_PER_SLOW_TASK;
        self
    }

    pub fn budget(&self) -> Budget {
        self.budget
    }

    /// Whether frame `k` runs the 5 ms task.
    pub fn runs_slow_task(&self, frame: u64) -> bool {
        frame % FRAMES_PER_SLOW_TASK == self.slow_phase
    }

    /// Runs the tasks of frame `frame` in the documented order, on any
    /// arithmetic.
    pub fn run_tasks<A: Arith, F: Firmware<A> + ?Sized>(
        &self,
        ar: &mut A,
        frame: u64,
        firmware: &mut F,
    ) {
        ar.task(Task::Fast, |ar| firmware.fast(ar, 0));
        ar.task(Task::Estimator, |ar| firmware.estimator(ar));
        if self.runs_slow_task(frame) {
            ar.task(Task::Slow, |ar| firmware.slow(ar));
        }
        // slots 1..7 run back to back: one task span holds them all (the
        // task's cycles are the same, with a seventh of the bookkeeping)
        ar.task(Task::Fast, |ar| {
            firmware.fast_slots(ar, 1..FAST_SLOTS_PER_FRAME)
        });
    }

    /// Runs frame `frame` on any arithmetic and closes it.
    pub fn step<A: Arith, F: Firmware<A> + ?Sized>(
        &self,
        ar: &mut A,
        frame: u64,
        firmware: &mut F,
    ) {
        self.run_tasks(ar, frame, firmware);
        ar.end_frame(self.budget.cycles_per_frame);
    }

    /// Runs one 1 ms frame on the emulated CPU and closes it.
    pub fn run_frame<F: Firmware<Cpu> + ?Sized>(
        &mut self,
        cpu: &mut Cpu,
        firmware: &mut F,
    ) -> FrameSummary {
        self.run_tasks(cpu, cpu.frame_index(), firmware);
        cpu.close_frame(self.budget.cycles_per_frame)
    }
}
