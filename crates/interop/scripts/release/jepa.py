"""Stand-in for the Fast-LeWM release's `jepa.py` (class `JEPA`), for fixtures under its names.

Same attributes and verbs as the release (encode, predict through `pred_proj`, the planner's
rollout, the self-consistency rollout in hops of blocks, criterion, get_cost), written from a
reading of it, not copied. As in `module.py`, inputs are cast to the weights' dtype where the
release calls `.float()`, so a float64 copy gives exact fixtures.
"""

import ast

import torch
import torch.nn.functional as F
from torch import nn


class JEPA(nn.Module):
    def __init__(self, encoder, predictor, action_encoder, projector=None, pred_proj=None):
        super().__init__()
        self.encoder = encoder
        self.predictor = predictor
        self.action_encoder = action_encoder
        self.projector = projector or nn.Identity()
        self.pred_proj = pred_proj or nn.Identity()
        self.consistency_loss_weight = 0.0
        self.action_num_blocks_per_step = None

    @staticmethod
    def _initial_action_condition_latent(action, latent):
        return latent[:, :1]

    def _dtype(self):
        return next(self.parameters()).dtype

    def encode(self, info):
        """info["pixels"] [B, T, 3, H, W] (normalised) -> info["emb"] [B, T, D]; with
        info["action"] also info["act_emb"], conditioned on the first latent alone."""
        pixels = info["pixels"].to(self._dtype())
        b, t = pixels.shape[:2]
        out = self.encoder(pixels.reshape(b * t, *pixels.shape[2:]), interpolate_pos_encoding=True)
        emb = self.projector(out.last_hidden_state[:, 0])
        info["emb"] = emb.reshape(b, t, -1)
        if "action" in info:
            anchor = self._initial_action_condition_latent(info["action"], info["emb"])
            info["act_emb"] = self.action_encoder(info["action"], latent=anchor)
        return info

    def predict(self, emb, act_emb):
        """emb [B, D] or [B, T, D], act_emb [B, F, D] -> pred_proj of every predictor output."""
        preds = self.predictor(emb, act_emb)
        if preds.dim() == 2:
            return self.pred_proj(preds)
        if preds.dim() == 3:
            b, t, d = preds.shape
            return self.pred_proj(preds.reshape(b * t, d)).reshape(b, t, -1)
        raise ValueError(f"Unexpected predictor output rank: {preds.dim()}")

    def _action_encoder_input_dim(self):
        enc = getattr(self.action_encoder, "impl", self.action_encoder)
        return int(getattr(enc, "input_dim", 0) or 0)

    @staticmethod
    def _parse_action_num_blocks_per_step(value):
        if value is None:
            return None
        if torch.is_tensor(value):
            value = value.detach().cpu().tolist()
        elif isinstance(value, str):
            text = value.strip()
            if not text:
                return None
            value = ast.literal_eval(text) if text[0] in "[(" else text.split(",")
        elif isinstance(value, (int, float)):
            value = [value]
        blocks = [int(v) for v in value]
        return blocks or None

    def _rollout_consistency_weight(self, info_dict):
        w = info_dict.get("consistency_loss_weight", getattr(self, "consistency_loss_weight", 0.0))
        if w is None:
            return 0.0
        return float(w.detach().item() if torch.is_tensor(w) else w)

    def _rollout_consistency_blocks(self, info_dict):
        return self._parse_action_num_blocks_per_step(
            info_dict.get("action_num_blocks_per_step", getattr(self, "action_num_blocks_per_step", None))
        )

    @staticmethod
    def prediction_loss(pred_emb, target_emb, *, supervise_last_state_only=False):
        if supervise_last_state_only:
            pred_emb, target_emb = pred_emb[..., -1:, :], target_emb[..., -1:, :]
        return (pred_emb - target_emb).pow(2).mean()

    def _blocks_of(self, action_sequence):
        """[B, S, T, F * a] packed candidates -> [B * S, T, F, a] action blocks."""
        a = self._action_encoder_input_dim()
        packed = int(action_sequence.shape[-1])
        if packed % a != 0:
            raise ValueError(f"packed action dim {packed} is not a multiple of action_encoder.input_dim {a}")
        b, s, t = action_sequence.shape[:3]
        return action_sequence.reshape(b * s, t, packed // a, a)

    def rollout(self, info, action_sequence):
        """Encode the first context frame, then per step t one prefix pass over that step's
        blocks from the latest latent, appending its last prediction: info["predicted_emb"]
        [B, S, 1 + T, D] (and with info["return_intermediate_latents"] every prefix's prediction
        in info["predicted_emb_trajectory"])."""
        assert "pixels" in info, "pixels not in info_dict"
        dense = bool(info.get("return_intermediate_latents", False))
        b, s = action_sequence.shape[:2]
        blocks = self._blocks_of(action_sequence)
        init = {k: v[:, 0] for k, v in info.items() if torch.is_tensor(v)}
        init.pop("action", None)
        init = self.encode(init)
        emb = info["emb"] = init["emb"].unsqueeze(1).expand(b, s, -1, -1)
        emb = emb.reshape(b * s, *emb.shape[2:]).clone()
        start = emb
        segments = []
        for step in range(action_sequence.shape[2]):
            act_emb = self.action_encoder(blocks[:, step], return_last_only=not dense, latent=emb[:, -1:])
            pred_all = self.predict(emb[:, -1:], act_emb)
            segments.append(pred_all)
            emb = torch.cat([emb, pred_all[:, -1:]], dim=1)
        info["predicted_emb"] = emb.reshape(b, s, *emb.shape[1:])
        if dense:
            traj = torch.cat([start, *segments], dim=1)
            info["predicted_emb_trajectory"] = traj.reshape(b, s, *traj.shape[1:])
        return info

    def rollout_action_num_blocks_per_step(self, initial_emb, action_sequence, action_num_blocks_per_step):
        """The same rollout with each step's blocks cut into hops (e.g. [2, 3]): every hop is its
        own prefix pass from the latent the previous hop reached. Returns [B, S, 1 + T, D]."""
        b, s = action_sequence.shape[:2]
        hops = self._parse_action_num_blocks_per_step(action_num_blocks_per_step)
        emb = initial_emb.reshape(b * s, *initial_emb.shape[2:]).clone()
        blocks = self._blocks_of(action_sequence)
        ends = []
        for step in range(action_sequence.shape[2]):
            lo = 0
            for n in hops:
                act_emb = self.action_encoder(blocks[:, step, lo : lo + n], return_last_only=True, latent=emb[:, -1:])
                emb = torch.cat([emb, self.predict(emb[:, -1:], act_emb)[:, -1:]], dim=1)
                lo += n
            ends.append(emb[:, -1:])
        ends = torch.cat(ends, dim=1)
        return torch.cat([initial_emb, ends.reshape(b, s, *ends.shape[1:])], dim=2)

    def criterion(self, info_dict):
        """[B, S] terminal cost: squared distance of the last predicted latent to the goal's last,
        plus `consistency_loss_weight` times its squared distance to the hop rollout's last."""
        pred = info_dict["predicted_emb"]
        goal = info_dict["goal_emb"]
        if goal.dim() == pred.dim() - 1:
            goal = goal.unsqueeze(1)
        if goal.dim() != pred.dim():
            raise ValueError(f"goal rank does not fit: pred={tuple(pred.shape)}, goal={tuple(goal.shape)}")
        last = pred[..., -1:, :]
        dims = tuple(range(2, last.dim()))
        cost = F.mse_loss(last, goal[..., -1:, :].detach().expand_as(last), reduction="none").sum(dim=dims)
        w = self._rollout_consistency_weight(info_dict)
        if w != 0.0:
            hop_last = info_dict["consistency_predicted_emb"][..., -1:, :]
            extra = F.mse_loss(last, hop_last, reduction="none").sum(dim=dims)
            info_dict["goal_cost"] = cost
            info_dict["consistency_cost"] = extra
            cost = cost + w * extra
        return cost

    def get_cost(self, info_dict, action_candidates):
        """Planner entry: encode info_dict["goal"], roll the candidates out from
        info_dict["pixels"], return criterion's [B, S] costs."""
        assert "goal" in info_dict, "goal not in info_dict"
        device = next(self.parameters()).device
        n = int(action_candidates.shape[1])
        for k in list(info_dict):
            v = info_dict[k]
            if torch.is_tensor(v):
                if v.dim() >= 2 and v.shape[1] == n:
                    v = v[:, :1]
                info_dict[k] = v.to(device)
        goal = {k: v[:, 0] for k, v in info_dict.items() if torch.is_tensor(v)}
        goal["pixels"] = goal["goal"]
        for k in info_dict:
            if k.startswith("goal_"):
                goal[k[len("goal_"):]] = goal.pop(k)
        goal.pop("action")
        info_dict["goal_emb"] = self.encode(goal)["emb"]
        info_dict = self.rollout(info_dict, action_candidates)
        if self._rollout_consistency_weight(info_dict) != 0.0:
            info_dict["consistency_predicted_emb"] = self.rollout_action_num_blocks_per_step(
                info_dict["predicted_emb"][..., :1, :], action_candidates, self._rollout_consistency_blocks(info_dict)
            )
        return self.criterion(info_dict)
