// A shared piece (`kernel::SORTED_SEARCH`), included after the prelude by the kernels
// that search a sorted list (`candidates.wgsl`'s deaths, `compact.wgsl`'s drops). The
// includer defines `sorted_at(k)`, entry `k` of its list (ascending). CPU twin:
// `slice::binary_search`.

// Whether `x` is among the first `len` entries of the includer's list.
fn in_sorted(x: u32, len: u32) -> bool {
    var lo = 0u;
    var hi = len;
    while (lo < hi) {
        let mid = lo + (hi - lo) / 2u;
        let v = sorted_at(mid);
        if (v == x) {
            return true;
        }
        if (v < x) {
            lo = mid + 1u;
        } else {
            hi = mid;
        }
    }
    return false;
}
