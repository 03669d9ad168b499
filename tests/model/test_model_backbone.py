import pytest
import torch
import torch.nn.functional as F

from model import create_model
from model.attention import SubSampleAttention, _view_causal_mask
from model.errors import InputShapeError
from model.tokens import combine_tokens, map_to_tokens, split_tokens, tokens_to_map, tokens_to_patches

pytestmark = pytest.mark.timeout(60)


def _tiny_osfpi(**kw):
    # Same code path as osfpi (mix attention with spatial reduction, PEG, 3 stages), tiny widths.
    args = dict(embed_dims=(16, 32, 48), num_heads=(1, 2, 3), mlp_ratios=(2, 2, 2), depths=(2, 2, 2),
                sr_ratios=(8, 4, 2), fpn_width=16, drop_path_rate=0.0)
    args.update(kw)
    return create_model("osfpi", **args)


def test_tokens_round_trip():
    a, b = torch.randn(2, 5, 3, 4), torch.randn(2, 5, 6, 8)
    joined = combine_tokens([map_to_tokens(a), map_to_tokens(b)])
    ua, ub = split_tokens(joined, [(3, 4), (6, 8)])
    assert torch.equal(tokens_to_map(ua, (3, 4)), a) and torch.equal(tokens_to_map(ub, (6, 8)), b)


def test_satellite_does_not_change_uav_maps_but_uav_changes_satellite_maps():
    m = _tiny_osfpi().eval()
    uav, sat = m.example_inputs(2, 64, 256)
    sat2 = torch.rand_like(sat)
    uav2 = torch.rand_like(uav)
    with torch.no_grad():
        fu, fs = m.features(uav, sat)
        fu_b, _ = m.features(uav, sat2)
        _, fs_c = m.features(uav2, sat)
    for a, b in zip(fu, fu_b):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-6)
    for a, c in zip(fs, fs_c):
        assert (a - c).abs().max() > 1e-4


def test_single_view_attention_is_plain_global_subsample_attention():
    attn = SubSampleAttention(16, 2, sr_ratio=2).eval()
    x = torch.randn(1, 64, 16)
    with torch.no_grad():
        y = attn(x, [(8, 8)])
        # reference: timm's GlobalSubSampleAttn written out
        q = attn.q(x).reshape(1, 64, 2, 8).permute(0, 2, 1, 3)
        sr = attn.sr
        red = attn.norm(map_to_tokens(F.conv2d(tokens_to_map(x, (8, 8)), sr.weight, sr.bias, stride=sr.stride)))
        k, v = attn.kv(red).reshape(1, -1, 2, 2, 8).permute(2, 0, 3, 1, 4)
        ref = ((q @ k.transpose(-2, -1)) * 8 ** -0.5).softmax(-1) @ v
        ref = attn.proj(ref.transpose(1, 2).reshape(1, 64, 16))
    torch.testing.assert_close(y, ref, rtol=1e-5, atol=1e-6)


def test_gradients_reach_both_views_and_shared_patch_embedding():
    m = _tiny_osfpi().train()
    uav, sat = m.example_inputs(2, 64, 256)
    uav.requires_grad_(True)
    sat.requires_grad_(True)
    out = m(uav, sat)
    (out.cls.mean() + out.offset.mean()).backward()
    assert uav.grad is not None and uav.grad.abs().sum() > 0
    assert sat.grad is not None and sat.grad.abs().sum() > 0
    for i in range(3):
        g = m.backbone.patch_embeds[i].proj.weight.grad
        assert g is not None and g.abs().sum() > 0
    # one patch embedding serves both views: there is no second copy
    assert sum(1 for n, _ in m.named_parameters() if n.endswith("patch_embeds.0.proj.weight")) == 1


def test_uav_only_loss_reaches_patch_embedding_through_uav_view():
    m = _tiny_osfpi().train()
    uav, sat = m.example_inputs(1, 64, 256)
    fu, _ = m.features(uav, sat)
    fu[0].sum().backward()
    assert m.backbone.patch_embeds[0].proj.weight.grad.abs().sum() > 0


def test_osfpi_s_localises_an_exact_crop_at_initialisation():
    # Our matching initialisation (NCC head, search residual, zero-init PEG): template matching from step 0.
    m = create_model("osfpi_s").eval()
    sat = torch.nn.functional.avg_pool2d(torch.rand(4, 3, 192, 192), 5, 1, 2)
    rows, cols = [40, 100, 150, 77], [60, 130, 41, 99]
    uav = torch.stack([sat[i, :, r - 24:r + 24, c - 24:c + 24] for i, (r, c) in enumerate(zip(rows, cols))])
    with torch.no_grad():
        out = m(uav, sat)
    from model import postprocess
    pred = postprocess(out.cls, None)
    gt = torch.tensor([[r - 0.5, c - 0.5] for r, c in zip(rows, cols)])
    assert (pred.rc - gt).abs().max() <= 6.0


def test_spatial_reduction_over_all_views_equals_the_conv_on_each_view():
    """One GEMM over every view's patches is the reduction conv applied to each map (fp32, random weights),
    and a map the ratio does not divide goes through the conv itself (dropping its last rows/cols)."""
    g = torch.Generator().manual_seed(3)
    attn = SubSampleAttention(16, 2, sr_ratio=4).eval()
    sr = attn.sr
    for sizes in ([(8, 8), (16, 12)], [(6, 9), (16, 16)]):
        views = [torch.randn(2, h * w, 16, generator=g) for h, w in sizes]
        with torch.no_grad():
            got = sr(views, sizes)
            ref = combine_tokens([map_to_tokens(F.conv2d(tokens_to_map(v, s), sr.weight, sr.bias, stride=4))
                                  for v, s in zip(views, sizes)])
        assert got.shape == ref.shape
        torch.testing.assert_close(got, ref, rtol=1e-5, atol=1e-5)


def test_tokens_to_patches_refuses_a_map_the_patch_does_not_divide():
    with pytest.raises(InputShapeError, match="6x9"):
        tokens_to_patches(torch.zeros(1, 54, 4), (6, 9), 4)


def test_tokens_to_map_is_a_channels_last_view():
    x = torch.randn(2, 12, 5)
    m = tokens_to_map(x, (3, 4))
    assert m.data_ptr() == x.data_ptr() and m.is_contiguous(memory_format=torch.channels_last)


def test_mix_attention_in_one_masked_call_equals_one_call_per_view():
    """View i's queries see the keys of views 0..i, in the per-view calls and in the single masked call
    (the form used under torch.compile)."""
    g = torch.Generator().manual_seed(5)
    attn = SubSampleAttention(16, 2, sr_ratio=2).eval()
    sizes = [(4, 4), (8, 8)]
    x = torch.randn(1, 16 + 64, 16, generator=g)
    with torch.no_grad():
        got = attn(x, sizes)
        views = split_tokens(x, sizes)
        red = attn.norm(attn.sr(views, sizes))
        k, v = attn.kv(red).reshape(1, -1, 2, 2, 8).permute(2, 0, 3, 1, 4)
        q = attn.q(x).reshape(1, 80, 2, 8).permute(0, 2, 1, 3)
        outs, seen = [], 0
        for q_i, kv_n in zip(torch.split(q, [16, 64], dim=2), (4, 16)):
            seen += kv_n
            outs.append(((q_i @ k[:, :, :seen].transpose(-2, -1)) * 8 ** -0.5).softmax(-1) @ v[:, :, :seen])
        ref = attn.proj(torch.cat(outs, dim=2).transpose(1, 2).reshape(1, 80, 16))
        mask = _view_causal_mask([16, 64], [4, 16], x.device)
        masked = F.scaled_dot_product_attention(q, k, v, attn_mask=mask)
        masked = attn.proj(masked.transpose(1, 2).reshape(1, 80, 16))
    torch.testing.assert_close(got, ref, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(masked, ref, rtol=1e-5, atol=1e-6)
