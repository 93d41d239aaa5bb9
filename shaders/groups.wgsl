// Shared by every kernel: the linear index of a workgroup in a grid that `gpu::split_groups`
// spreads over y.

const GROUP_STRIDE: u32 = 32768u;

fn group_index(wid: vec3<u32>) -> u32 {
    return wid.x + wid.y * GROUP_STRIDE;
}
