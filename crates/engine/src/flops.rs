//! Exact floating-point operation counts of the dynamics for one CEM iteration (one `predict`
//! of `candidates` x H blocks), derived from the shapes: 2 m n k per product, 4 keys x width per
//! attention query (scores and weighted sum). Element-wise work (norms, activations, softmax)
//! is left out; it is O(rows x width), two orders below the products.
//!
//! Two counts: `executed`, what this engine runs (LeWM: modulation once per action, the growing
//! window's keys/values reused, the last layer only for the last token; Fast-LeWM: the shared
//! latent token once per plan, the fusion folded with the shared anchor, each value branch as
//! one layer; for the planner's cost, Fast-LeWM's last prefix layer past its keys/values and its
//! predictor on the last prefix only), and
//! `reference`, what the burn forward runs for the same result.

use fastlewm_model::{ModelConfig, ModelKind};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DynamicsFlops {
    pub executed: f64,
    pub reference: f64,
}

fn mm(m: usize, n: usize, k: usize) -> f64 {
    2.0 * (m * n * k) as f64
}

/// FLOPs of one `predict` of every output latent for `candidates` candidates over `nblocks`
/// planner blocks, with the anchor z shared by all candidates.
pub fn dynamics_flops(c: &ModelConfig, candidates: usize, nblocks: usize) -> DynamicsFlops {
    counted(c, candidates, nblocks, None)
}

/// FLOPs per CEM iteration of the planner's terminal cost: as [`dynamics_flops`], but Fast-LeWM's
/// pointwise predictor runs on the last prefix only (`Engine::predict_outputs`, and burn's
/// `WorldModel::predict_outputs`).
pub fn plan_dynamics_flops(c: &ModelConfig, candidates: usize, nblocks: usize) -> DynamicsFlops {
    counted(c, candidates, nblocks, Some(1))
}

/// `predictor_rows`: Fast-LeWM predictor rows the engine runs per candidate (None: all).
fn counted(c: &ModelConfig, candidates: usize, nblocks: usize, predictor_rows: Option<usize>) -> DynamicsFlops {
    let d = c.latent_dim;
    let bd = c.action_block_dim();
    let m = nblocks * c.frameskip * c.action_dim / bd;
    // Action embedding per block, Linear -> Linear -> SiLU -> Linear: burn runs the first two
    // linears, the engine runs them merged.
    let embedding = |bottleneck: usize, hidden: usize| {
        (
            mm(m, hidden, bd) + mm(m, d, hidden),
            mm(m, bottleneck, bd) + mm(m, hidden, bottleneck) + mm(m, d, hidden),
        )
    };
    let (exec, reference) = match c.kind {
        ModelKind::FastLewm => {
            let f = &c.fast;
            let (act_exec, act_ref) = embedding(f.token_dim, f.token_hidden);
            let inner = f.prefix_inner();
            let latent = usize::from(c.variant != fastlewm_model::Variant::NoStateToken);
            let layer =
                |tokens: usize| mm(tokens, 3 * inner, d) + mm(tokens, d, inner) + 2.0 * mm(tokens, f.prefix_mlp_dim, d);
            let attn = |first_key: usize, tokens: usize| -> f64 {
                (0..tokens).map(|j| 4.0 * ((j + 1 + first_key) * inner) as f64).sum()
            };
            // Per predictor row: fusion, blocks (modulation, value branch, MLP), pred_proj. The
            // engine's value branch is one [D, D] layer and, with the anchor shared, its fusion
            // reads p alone (D inputs, not 3D).
            let vi = f.value_inner();
            let tail = |rows: usize| mm(rows, d, f.fusion_hidden) + 2.0 * mm(rows, c.projector_hidden, d);
            let block = |rows: usize, value: f64| mm(rows, 6 * d, d) + value + 2.0 * mm(rows, f.predictor_mlp_dim, d);
            let predictor_exec = |rows: usize| {
                mm(rows, f.fusion_hidden, d) + tail(rows) + f.predictor_depth as f64 * block(rows, mm(rows, d, d))
            };
            let predictor_ref = |rows: usize| {
                mm(rows, f.fusion_hidden, 3 * d)
                    + tail(rows)
                    + f.predictor_depth as f64 * block(rows, mm(rows, vi, d) + mm(rows, d, vi))
            };
            let rows = predictor_rows.unwrap_or(m).min(m);
            // The last prefix layer over `tokens` tokens, the first `first_key` keys (the
            // latent token) from elsewhere: keys/values for every token, the rest for the wanted
            // (last `rows`) prefixes only (the engine and burn alike; burn's queries for every
            // token, the engine's for the wanted ones, `q_all` false); all of it for every output.
            let last_layer = |first_key: usize, tokens: usize, q_all: bool| {
                if predictor_rows.is_none() {
                    return layer(tokens) + attn(first_key, tokens);
                }
                mm(tokens, 2 * inner, d)
                    + mm(if q_all { tokens } else { rows }, inner, d)
                    + mm(rows, d, inner)
                    + 2.0 * mm(rows, f.prefix_mlp_dim, d)
                    + (tokens - rows..tokens)
                        .map(|j| 4.0 * ((j + 1 + first_key) * inner) as f64)
                        .sum::<f64>()
            };
            let depth = f.prefix_depth.saturating_sub(1) as f64;
            let prefix_exec = depth * (layer(m) + attn(latent, m)) + last_layer(latent, m, false);
            let prefix_ref = depth * (layer(m + latent) + attn(0, m + latent)) + last_layer(0, m + latent, true);
            let latent_ref = latent as f64 * (mm(1, f.latent_hidden, d) + mm(1, d, f.latent_hidden));
            (
                act_exec + prefix_exec + predictor_exec(rows),
                act_ref + latent_ref + prefix_ref + predictor_ref(rows),
            )
        }
        ModelKind::Lewm => {
            let l = &c.lewm;
            let inner = l.heads * l.head_dim;
            let depth = l.depth as f64;
            let qkv = |tokens: usize| mm(tokens, 3 * inner, d);
            let rest = |tokens: usize| mm(tokens, d, inner) + 2.0 * mm(tokens, l.mlp_dim, d);
            let adaln = |tokens: usize| mm(tokens, 6 * d, d);
            let attn = |keys: usize| 4.0 * (keys * inner) as f64;
            let proj = mm(1, c.projector_hidden, d) + mm(1, d, c.projector_hidden);
            let ae = &c.action_embedder;
            let (act_exec, act_ref) = embedding(ae.bottleneck, ae.hidden);
            let (mut exec, mut reference) = (act_exec + depth * adaln(m), act_ref);
            let (mut prev_start, mut cached) = (usize::MAX, 0);
            for len in 1..=m {
                let start = len.saturating_sub(c.history);
                let t = len - start;
                // burn: the whole window through every layer, modulation per token per step.
                let all_attn: f64 = (0..t).map(|p| attn(p + 1)).sum();
                reference += depth * (adaln(t) + qkv(t) + all_attn + rest(t)) + proj;
                let first = if start == prev_start { cached } else { 0 };
                let new_attn: f64 = (first..t).map(|p| attn(p + 1)).sum();
                let nn = t - first;
                exec += (depth - 1.0) * (qkv(nn) + new_attn + rest(nn)) + qkv(nn) + attn(t) + rest(1) + proj;
                (prev_start, cached) = (start, t);
            }
            (exec, reference)
        }
    };
    DynamicsFlops {
        executed: exec * candidates as f64,
        reference: reference * candidates as f64,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fastlewm_model::Variant;

    #[test]
    fn paper_counts_by_hand() {
        // Fast-LeWM paper, one candidate, H = 5, A = 2. Predictor per row: fusion 192*768 +
        // 768*192 (anchor folded), per block modulation 192*1152 + value 192*192 + MLP
        // 2*192*2048, pred_proj 2*192*2048.
        let c = ModelConfig::preset("paper", ModelKind::FastLewm, 2).unwrap();
        let f = dynamics_flops(&c, 1, 5);
        let row = 2.0
            * (2.0 * 192.0 * 768.0
                + 6.0 * (192.0 * 1152.0 + 192.0 * 192.0 + 2.0 * 192.0 * 2048.0)
                + 2.0 * 192.0 * 2048.0);
        let action = 5.0 * 2.0 * (10.0 * 768.0 + 768.0 * 192.0);
        let prefix_layer = 5.0 * 2.0 * (192.0 * 576.0 + 192.0 * 192.0 + 2.0 * 192.0 * 768.0);
        let attn = 4.0 * 192.0 * (2.0 + 3.0 + 4.0 + 5.0 + 6.0);
        assert_eq!(f.executed, 5.0 * row + action + 3.0 * (prefix_layer + attn));
        // burn: the fusion over 576 inputs, the value branch through its 1024 units, the action
        // bottleneck of 32, and the latent token per candidate.
        let unfolded = 2.0 * (2.0 * 192.0 * 768.0 + 6.0 * (2.0 * 192.0 * 1024.0 - 192.0 * 192.0));
        let tokens = 5.0 * 2.0 * (10.0 * 32.0 + 32.0 * 768.0 - 10.0 * 768.0);
        let latent = 2.0 * 2.0 * 192.0 * 768.0;
        let prefix_ref = 5.0 * 2.0 * (192.0 * 576.0 + 192.0 * 192.0 + 2.0 * 192.0 * 768.0) * 6.0 / 5.0;
        let attn_ref = 4.0 * 192.0 * (1.0 + 2.0 + 3.0 + 4.0 + 5.0 + 6.0);
        assert_eq!(
            f.reference,
            5.0 * (row + unfolded) + action + tokens + latent + 3.0 * (prefix_ref + attn_ref)
        );
        // LeWM's reference runs 1 + 2 + 3 + 3 + 3 window tokens, the engine 1 + 1 + 1 + 3 + 3.
        let l = ModelConfig::preset("paper", ModelKind::Lewm, 2).unwrap();
        let g = dynamics_flops(&l, 1, 5);
        assert!(
            g.executed < 0.8 * g.reference && g.executed > 0.5 * g.reference,
            "{g:?}"
        );
        // The planner's cost: one predictor row per candidate instead of five, and the last
        // prefix layer's query, attention, projection and MLP for the last token only (it
        // attends to the latent token and all five actions).
        let p = plan_dynamics_flops(&c, 1, 5);
        let last_layer =
            2.0 * (5.0 * 192.0 * 384.0 + 192.0 * 192.0 + 192.0 * 192.0 + 2.0 * 192.0 * 768.0) + 4.0 * 192.0 * 6.0;
        assert_eq!(p.executed, row + action + 2.0 * (prefix_layer + attn) + last_layer);
        assert_eq!(plan_dynamics_flops(&l, 1, 5), g);
        let long = l.with_variant(Variant::LongAction).unwrap();
        let h = dynamics_flops(&long, 1, 5);
        assert!(h.executed < g.executed / 4.0);
    }
}
