//! A counting global allocator: per thread, the bytes live and their peak since the last
//! [`peak_during`], so a fuzz run can tell an input that makes a decoder allocate far more than
//! it read. A single request above [`HUGE_REQUEST`] is flagged before it is forwarded, because
//! if the system refuses it the process aborts and no `catch_unwind` can report the input.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// A single allocation request this large is a bug in itself (no decoder input is 1 GiB).
pub const HUGE_REQUEST: usize = 1 << 30;

/// The allocator: the system's, with counters.
pub struct Meter;

thread_local! {
    static LIVE: Cell<isize> = const { Cell::new(0) };
    static PEAK: Cell<isize> = const { Cell::new(0) };
    static HUGE: Cell<usize> = const { Cell::new(0) };
    /// The input being decoded and its target's name, for the message written just before a
    /// huge request (which may abort the process); set only while [`measure`] borrows them.
    static CURRENT: Cell<(*const u8, usize)> = const { Cell::new((std::ptr::null(), 0)) };
    static CURRENT_TARGET: Cell<&'static str> = const { Cell::new("") };
}

fn grew(n: usize) {
    let _ = LIVE.try_with(|live| {
        let now = live.get().wrapping_add(n as isize);
        live.set(now);
        let _ = PEAK.try_with(|peak| {
            if now > peak.get() {
                peak.set(now);
            }
        });
    });
}

fn shrank(n: usize) {
    let _ = LIVE.try_with(|live| live.set(live.get().wrapping_sub(n as isize)));
}

fn flag_huge(size: usize) {
    let _ = HUGE.try_with(|h| h.set(h.get().max(size)));
    let Ok((ptr, len)) = CURRENT.try_with(Cell::get) else { return };
    let target = CURRENT_TARGET.try_with(Cell::get).unwrap_or("");
    if ptr.is_null() {
        return;
    }
    // SAFETY: `measure` sets this pointer only for the duration of the call that borrows it.
    let input = unsafe { std::slice::from_raw_parts(ptr, len) };
    eprintln!(
        "fuzz: target {target} requested {size} bytes in one allocation; input ({len} bytes): {:?}",
        String::from_utf8_lossy(input)
    );
    let path = std::env::temp_dir().join(format!("qfleet-fuzz-huge-allocation-{target}.bin"));
    if std::fs::write(&path, input).is_ok() {
        eprintln!("fuzz: input saved as {}", path.display());
    }
}

// SAFETY: every method forwards to `System` with the same arguments; the counters are
// thread-local cells without destructors, so they neither lock nor allocate.
unsafe impl GlobalAlloc for Meter {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if layout.size() >= HUGE_REQUEST {
            flag_huge(layout.size());
        }
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            grew(layout.size());
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if layout.size() >= HUGE_REQUEST {
            flag_huge(layout.size());
        }
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            grew(layout.size());
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) };
        shrank(layout.size());
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if new_size >= HUGE_REQUEST {
            flag_huge(new_size);
        }
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            // Counted as old + new at the moment of the copy, then the old block is gone.
            grew(new_size);
            shrank(layout.size());
        }
        p
    }
}

/// What one measured call allocated.
#[derive(Clone, Copy, Debug, Default)]
pub struct Usage {
    /// Highest bytes live above the level at the start of the call.
    pub peak: usize,
    /// The largest single request at or above [`HUGE_REQUEST`], 0 if none.
    pub huge: usize,
}

/// Run `f` on `input` for `target`, measuring the peak of bytes live on this thread above the
/// level when it started.
pub fn measure<R>(target: &'static str, input: &[u8], f: impl FnOnce() -> R) -> (R, Usage) {
    /// Forgets the borrowed input even if `f` unwinds.
    struct Forget;
    impl Drop for Forget {
        fn drop(&mut self) {
            CURRENT.with(|c| c.set((std::ptr::null(), 0)));
        }
    }
    CURRENT.with(|c| c.set((input.as_ptr(), input.len())));
    CURRENT_TARGET.with(|c| c.set(target));
    let forget = Forget;
    let start = LIVE.with(Cell::get);
    PEAK.with(|p| p.set(start));
    HUGE.with(|h| h.set(0));
    let out = f();
    let peak = PEAK.with(Cell::get);
    let huge = HUGE.with(Cell::get);
    drop(forget);
    (out, Usage { peak: usize::try_from(peak.saturating_sub(start)).unwrap_or(0), huge })
}
