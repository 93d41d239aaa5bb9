#import groups
#import batch

// Indirect dispatch arguments from the GPU-written batch sizes, one invocation: for every
// (count, workgroup size) pair of the host's table, x * y workgroups covering the count, x at
// most GROUP_STRIDE (kernels fold `workgroup_id.y` back with `group_index`).

// Which count an entry covers (mirrors `Count` in crates/wgnerf/src/kernels/dispatch_args.rs).
const COUNT_RAYS: u32 = 0u;
const COUNT_SAMPLES: u32 = 1u;
const COUNT_POINTS: u32 = 2u;

struct Entry {
    count: u32,
    group_size: u32,
    _p0: u32,
    _p1: u32,
}

@group(0) @binding(0) var<storage, read> batch: Batch;
@group(0) @binding(1) var<storage, read> entries: array<Entry>;
@group(0) @binding(2) var<storage, read_write> args: array<u32>; // [x, y, z] per entry

@compute @workgroup_size(64)
fn write_args(@builtin(local_invocation_index) e: u32) {
    if (e >= arrayLength(&entries)) {
        return;
    }
    let entry = entries[e];
    var n = batch.n_rays;
    if (entry.count == COUNT_SAMPLES) {
        n = batch.n_samples;
    } else if (entry.count == COUNT_POINTS) {
        n = batch.n_points;
    }
    let groups = (n + entry.group_size - 1u) / entry.group_size;
    let x = min(groups, GROUP_STRIDE);
    var y = 1u;
    if (groups > GROUP_STRIDE) {
        y = (groups + GROUP_STRIDE - 1u) / GROUP_STRIDE;
    }
    args[3u * e] = x;
    args[3u * e + 1u] = y;
    args[3u * e + 2u] = 1u;
}
