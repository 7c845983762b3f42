//! `retain_freed_memory`, in a test binary of its own: the allocator's settings are
//! process-wide, and glibc's defaults must still be in force when the test starts.

#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[test]
fn blocks_up_to_32_mib_come_from_the_heap_once_freed_memory_is_retained() {
    use std::hint::black_box;
    // Bytes in blocks that glibc mapped from the kernel (not in its heap).
    let mapped = || unsafe { libc::mallinfo2() }.hblkhd;
    const MIB: usize = 1 << 20;

    // Under the defaults a 16 MiB block is mapped; freeing it raises glibc's dynamic
    // threshold to 16 MiB, so a 24 MiB block is mapped as well, and the threshold is then
    // 24 MiB.
    for size in [16 * MIB, 24 * MIB] {
        let before = mapped();
        let block = black_box(vec![1u8; size]);
        assert!(mapped() >= before + size, "glibc's defaults map a block of {size} bytes");
        drop(block);
    }

    assert!(read_nets::retain_freed_memory(), "no MALLOC_* setting in the test's environment");
    let before = mapped();
    let block = black_box(vec![1u8; 28 * MIB]);
    assert_eq!(mapped(), before, "a 28 MiB block comes from the heap");
    drop(block);
    let block = black_box(vec![1u8; 48 * MIB]);
    assert!(mapped() >= before + 48 * MIB, "blocks above 32 MiB are still mapped");
    drop(block);
}
