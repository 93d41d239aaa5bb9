// mlp_forward's inference variant: nothing kept, and no activation buffer bound.

fn keep_acts(acc: array<vec4<f32>, TQ>, j: u32, act_col: u32, first: u32) {}
