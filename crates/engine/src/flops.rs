//! Exact floating-point operation counts of the dynamics for one CEM iteration (one `predict`
//! of `candidates` x H blocks), derived from the shapes: 2 m n k per product, 4 keys x width per
//! attention query (scores and weighted sum). Element-wise work (norms, activations, softmax)
//! is left out; it is O(rows x width), two orders below the products.
//!
//! Two counts: `executed`, what this engine runs (modulation once per action, the growing
//! window's keys/values reused, the shared state token once per plan, Fast-LeWM's first
//! modulation head folded with the shared anchor, the last layer only for
//! the last token; for the planner's cost, Fast-LeWM's last prefix layer past its keys/values
//! and its predictor on the last prefix only), and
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
/// parallel predictor runs on the last prefix only (`Engine::predict_outputs`, and burn's
/// `WorldModel::predict_outputs`).
pub fn plan_dynamics_flops(c: &ModelConfig, candidates: usize, nblocks: usize) -> DynamicsFlops {
    counted(c, candidates, nblocks, Some(1))
}

/// `predictor_rows`: Fast-LeWM predictor rows the engine runs per candidate (None: all).
fn counted(c: &ModelConfig, candidates: usize, nblocks: usize, predictor_rows: Option<usize>) -> DynamicsFlops {
    let d = c.latent_dim;
    let ae = &c.action_embedder;
    let bd = c.action_block_dim();
    let m = nblocks * c.frameskip * c.action_dim / bd;
    // Action embedding per block: burn runs both linears; the engine runs them merged.
    let act_ref = mm(m, ae.bottleneck, bd) + mm(m, ae.hidden, ae.bottleneck) + mm(m, d, ae.hidden);
    let act_exec = mm(m, ae.hidden, bd) + mm(m, d, ae.hidden);
    let (exec, reference) = match c.kind {
        ModelKind::FastLewm => {
            let f = &c.fast;
            let state = usize::from(c.variant != fastlewm_model::Variant::NoStateToken);
            let layer = |tokens: usize| mm(tokens, 3 * d, d) + mm(tokens, d, d) + 2.0 * mm(tokens, f.prefix_mlp_dim, d);
            let attn = |first_key: usize, tokens: usize| -> f64 {
                (0..tokens).map(|j| 4.0 * ((j + 1 + first_key) * d) as f64).sum()
            };
            let predictor = |rows: usize| {
                f.predictor_depth as f64
                    * (mm(rows, f.modulation_hidden, d)
                        + mm(rows, 3 * d, f.modulation_hidden)
                        + 2.0 * mm(rows, f.predictor_mlp_dim, d))
            };
            let rows = predictor_rows.unwrap_or(m).min(m);
            // The last prefix layer over `tokens` tokens, the first `first_key` keys (the
            // state token) from elsewhere: keys/values for every token, the rest for the wanted
            // (last `rows`) prefixes only (the engine and burn alike; burn's queries for every
            // token, the engine's for the wanted ones, `q_all` false); all of it for every output.
            let last_layer = |first_key: usize, tokens: usize, q_all: bool| {
                if predictor_rows.is_none() {
                    return layer(tokens) + attn(first_key, tokens);
                }
                mm(tokens, 2 * d, d)
                    + mm(if q_all { tokens } else { rows }, d, d)
                    + mm(rows, d, d)
                    + 2.0 * mm(rows, f.prefix_mlp_dim, d)
                    + (tokens - rows..tokens)
                        .map(|j| 4.0 * ((j + 1 + first_key) * d) as f64)
                        .sum::<f64>()
            };
            let depth = f.prefix_depth.saturating_sub(1) as f64;
            let prefix_exec = depth * (layer(m) + attn(state, m)) + last_layer(state, m, false);
            let prefix_ref = depth * (layer(m + state) + attn(0, m + state)) + last_layer(0, m + state, true);
            let state_ref = state as f64 * (mm(1, f.state_hidden, d) + mm(1, d, f.state_hidden));
            // The shared anchor folds the first block's scale and shift into one D-wide head.
            let folded = mm(rows, d, f.modulation_hidden);
            (
                act_exec + prefix_exec + predictor(rows) - folded,
                act_ref + state_ref + prefix_ref + predictor(rows),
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
        // Fast-LeWM paper, one candidate, H = 5, A = 2: predictor per token and block
        // 2 (192*768 + 768*576 + 2*192*2048) = 2 752 512; x 5 tokens x 6 blocks.
        let c = ModelConfig::preset("paper", ModelKind::FastLewm, 2).unwrap();
        let f = dynamics_flops(&c, 1, 5);
        let predictor = 30.0 * 2_752_512.0;
        let action = 5.0 * 2.0 * (10.0 * 768.0 + 768.0 * 192.0);
        let prefix_layer = 5.0 * 2.0 * (192.0 * 576.0 + 192.0 * 192.0 + 2.0 * 192.0 * 768.0);
        let attn = 4.0 * 192.0 * (2.0 + 3.0 + 4.0 + 5.0 + 6.0);
        // The first block's modulation head, folded for the shared anchor: 384 outputs, not 576.
        let folded = 2.0 * 768.0 * 192.0;
        assert_eq!(
            f.executed,
            predictor - 5.0 * folded + action + 3.0 * (prefix_layer + attn)
        );
        assert!(f.reference > f.executed);
        // LeWM's reference runs 1 + 2 + 3 + 3 + 3 window tokens, the engine 1 + 1 + 1 + 3 + 3.
        let l = ModelConfig::preset("paper", ModelKind::Lewm, 2).unwrap();
        let g = dynamics_flops(&l, 1, 5);
        assert!(
            g.executed < 0.8 * g.reference && g.executed > 0.5 * g.reference,
            "{g:?}"
        );
        // The planner's cost: one predictor row per candidate instead of five, and the last
        // prefix layer's query, attention, projection and MLP for the last token only (it
        // attends to the state token and all five actions).
        let p = plan_dynamics_flops(&c, 1, 5);
        let last_layer =
            2.0 * (5.0 * 192.0 * 384.0 + 192.0 * 192.0 + 192.0 * 192.0 + 2.0 * 192.0 * 768.0) + 4.0 * 192.0 * 6.0;
        assert_eq!(
            p.executed,
            predictor / 5.0 - folded + action + 2.0 * (prefix_layer + attn) + last_layer
        );
        let skipped = 2.0 * 5.0 * (192.0 * 192.0 + 2.0 * 192.0 * 768.0) + 4.0 * 192.0 * (1.0 + 2.0 + 3.0 + 4.0 + 5.0);
        assert_eq!(p.reference, f.reference - predictor * 4.0 / 5.0 - skipped);
        assert_eq!(plan_dynamics_flops(&l, 1, 5), g);
        let long = l.with_variant(Variant::LongAction).unwrap();
        let h = dynamics_flops(&long, 1, 5);
        assert!(h.executed < g.executed / 4.0);
    }
}
