"""Learning from cameras: the pretrained-backbone features extractor (frozen or trained), its weights file, and DrQ's
random shift of the learner batch."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th

import silri_envs  # noqa: F401
from sb3_silri import HILSERL, SiLRI
from sb3_silri.common.vision import CachedFeaturesExtractor, PretrainedImageExtractor, ResNetBackbone, random_shift
from silri_envs.wrappers.backbone_features import BackboneFeatures

SIZE = 64


def image_env():
    return gym.make("silri/FetchReachImage-v0", image_size=SIZE, copilot_profile="unskilled", gating="sop", time_limit=10)


def extractor_kwargs(**kwargs):
    return dict(features_extractor_class=PretrainedImageExtractor, features_extractor_kwargs=dict(bottleneck_dim=32, **kwargs))


def backbone_parameters(model) -> dict[str, th.Tensor]:
    return {name: value.detach().clone() for name, value in model.actor.features_extractor.backbones.state_dict().items()}


@pytest.mark.parametrize("architecture", ["resnet18", "resnet10"])
def test_a_frozen_backbone_has_no_gradient_no_optimizer_state_and_keeps_its_statistics(architecture):
    model = SiLRI(
        "MultiInputPolicy",
        image_env(),
        learning_starts=8,
        buffer_size=1_000,
        intervention_buffer_size=1_000,
        batch_size=8,
        intervention_batch_size=8,
        behavior_pretrain_steps=2,
        actor_pretrain_steps=2,
        seed=0,
        policy_kwargs=dict(net_arch=[32], **extractor_kwargs(backbone=architecture)),
    )
    extractor = model.actor.features_extractor
    before = backbone_parameters(model)
    head_before = {name: value.clone() for name, value in extractor.heads.state_dict().items()}
    model.learn(24)
    after = backbone_parameters(model)
    # Weights and (resnet18's BatchNorm) running statistics exactly as loaded, although the policy trained.
    for name, value in before.items():
        assert th.equal(value, after[name]), name
    backbone = list(extractor.backbones.parameters())
    assert all(parameter.grad is None and not parameter.requires_grad for parameter in backbone)
    assert not any(parameter in model.actor.optimizer.state for parameter in backbone)
    assert not extractor.backbones.training and extractor.heads.training
    # The head did train.
    assert any(not th.equal(value, extractor.heads.state_dict()[name]) for name, value in head_before.items())


def test_an_unfrozen_backbone_trains_with_the_critic():
    model = HILSERL(
        "MultiInputPolicy",
        image_env(),
        learning_starts=8,
        buffer_size=1_000,
        intervention_buffer_size=1_000,
        batch_size=8,
        intervention_batch_size=8,
        seed=0,
        policy_kwargs=dict(net_arch=[32], **extractor_kwargs(freeze_backbone=False)),
    )
    critic_backbone = model.critic.features_extractor.backbones
    before = {name: value.detach().clone() for name, value in critic_backbone.state_dict().items()}
    model.learn(24)
    changed = [name for name, value in critic_backbone.state_dict().items() if not th.equal(value, before[name])]
    assert changed and all(parameter.requires_grad for parameter in critic_backbone.parameters())
    assert any(parameter in model.critic.optimizer.state for parameter in critic_backbone.parameters())


def test_a_weights_file_in_torchvisions_layout_round_trips_and_a_wrong_one_is_refused(tmp_path):
    th.manual_seed(1)
    source = ResNetBackbone("resnet18")
    # What torch.save(torchvision.models.resnet18().state_dict()) holds: the classifier too, which is ignored.
    state = {**source.state_dict(), "fc.weight": th.zeros(1000, 512), "fc.bias": th.zeros(1000)}
    th.save(state, tmp_path / "resnet18.pth")
    space = image_env().observation_space
    extractor = PretrainedImageExtractor(space, backbone="resnet18", backbone_weights=str(tmp_path / "resnet18.pth"))
    for name, value in source.state_dict().items():
        assert th.equal(extractor.backbones["shared"].state_dict()[name], value), name
    th.save(ResNetBackbone("resnet10").state_dict(), tmp_path / "resnet10.pth")
    with pytest.raises(ValueError, match="is not a resnet18 state dict in torchvision's layout"):
        PretrainedImageExtractor(space, backbone="resnet18", backbone_weights=str(tmp_path / "resnet10.pth"))
    with pytest.raises(FileNotFoundError, match="do not exist"):
        PretrainedImageExtractor(space, backbone_weights=str(tmp_path / "missing.pth"))


def test_one_backbone_per_camera_when_not_shared():
    space = image_env().observation_space
    extractor = PretrainedImageExtractor(space, share_backbone=False, pooling="spatial_softmax", bottleneck_dim=16)
    image_keys = [key for key in space.spaces if len(space[key].shape) == 3]
    assert sorted(extractor.backbones) == sorted(image_keys) and len(image_keys) == 2
    observations = {
        key: th.as_tensor(value[None]).float() / (255.0 if value.dtype == np.uint8 else 1.0)
        for key, value in space.sample().items()
    }
    assert extractor(observations).shape == (1, extractor.features_dim)


@pytest.mark.parametrize("dtype", [th.uint8, th.float32])
def test_random_shift_moves_images_keeps_shape_and_dtype_and_stays_within_the_pad(dtype):
    th.manual_seed(0)
    images = th.zeros(64, 3, 16, 16, dtype=dtype)
    images[:, :, 8, 8] = 200  # one bright pixel per image
    shifted = random_shift(images, pad=3)
    assert shifted.shape == images.shape and shifted.dtype == dtype
    assert not th.equal(shifted, images)
    rows, columns = [], []
    for image in shifted[:, 0]:
        row, column = (image == 200).nonzero()[0].tolist()
        rows.append(row - 8)
        columns.append(column - 8)
    assert max(map(abs, rows + columns)) <= 3 and len(set(zip(rows, columns, strict=True))) > 5
    assert th.equal(random_shift(images, pad=0), images)


def test_the_learner_batch_is_shifted_only_when_asked_and_state_observations_refuse_it():
    with pytest.raises(ValueError, match="image_augmentation_pad shifts camera images"):
        SiLRI("MultiInputPolicy", gym.make("silri/FetchReach-v0", copilot_profile=None), image_augmentation_pad=4)

    def batch(pad: int):
        model = SiLRI(
            "MultiInputPolicy", image_env(), learning_starts=1000, buffer_size=1_000, image_augmentation_pad=pad, seed=0
        )
        model.learn(12)
        np.random.seed(0)
        th.manual_seed(0)
        return model._sample_learner_batch(8)

    plain, shifted = batch(0), batch(4)
    key = next(name for name, value in plain.observations.items() if value.dim() == 4)
    assert shifted.observations[key].shape == plain.observations[key].shape
    assert shifted.observations[key].dtype == plain.observations[key].dtype
    assert not th.equal(shifted.observations[key], plain.observations[key])
    # Proprioception is never shifted.
    assert th.equal(shifted.observations["observation"], plain.observations["observation"])


def test_cached_features_give_the_frozen_extractor_s_output_and_the_learner_never_runs_the_backbone(tmp_path):
    th.manual_seed(3)
    th.save(ResNetBackbone("resnet10").state_dict(), tmp_path / "resnet10.pth")
    weights = str(tmp_path / "resnet10.pth")
    env = image_env()
    cached_env = BackboneFeatures(image_env(), backbone_weights=weights, dtype=np.float32)
    obs, _ = env.reset(seed=5)
    cached_obs, _ = cached_env.reset(seed=5)
    # Each camera is now its feature map (512 × 2 × 2 at 64 × 64); the state keys are untouched.
    assert cached_obs["side_image"].shape == (512, 2, 2) and cached_obs["side_image"].dtype == np.float32
    np.testing.assert_array_equal(cached_obs["observation"], obs["observation"])
    frozen = PretrainedImageExtractor(env.observation_space, backbone_weights=weights, bottleneck_dim=32)
    cached = CachedFeaturesExtractor(cached_env.observation_space, bottleneck_dim=32)
    cached.heads.load_state_dict(frozen.heads.state_dict())
    assert cached.features_dim == frozen.features_dim

    def batch(observation):
        # What SB3's preprocessing hands an extractor: uint8 frames scaled to [0, 1], everything else as float.
        return {
            key: th.as_tensor(value[None]).float() / (255.0 if value.dtype == np.uint8 else 1.0)
            for key, value in observation.items()
        }

    with th.no_grad():
        expected = frozen(batch(obs))
        got = cached(batch(cached_obs))
    np.testing.assert_allclose(got.numpy(), expected.numpy(), rtol=1e-4, atol=1e-5)
    # float16 maps (the default) change the features by rounding only.
    half = BackboneFeatures(image_env(), backbone_weights=weights).reset(seed=5)[0]["side_image"]
    assert half.dtype == np.float16
    np.testing.assert_allclose(half.astype(np.float32), cached_obs["side_image"], rtol=1e-2, atol=1e-2)
    # A SiLRI learner step on cached maps: the heads train, there is no backbone anywhere in the model.
    model = SiLRI(
        "MultiInputPolicy",
        cached_env,
        learning_starts=0,
        batch_size=8,
        intervention_batch_size=8,
        buffer_size=100,
        intervention_buffer_size=100,
        behavior_pretrain_steps=1,
        actor_pretrain_steps=0,
        seed=0,
        policy_kwargs=dict(net_arch=[32], features_extractor_class=CachedFeaturesExtractor),
    )
    assert not any(isinstance(module, ResNetBackbone) for module in model.policy.modules())
    before = [p.detach().clone() for p in model.actor.features_extractor.parameters()]
    model.learn(12)
    assert model.n_actor_updates > 0
    assert any(not th.equal(p, q) for p, q in zip(model.actor.features_extractor.parameters(), before, strict=True))


def test_backbone_features_refuses_what_it_cannot_encode():
    with pytest.raises(ValueError, match="needs Dict observations with camera keys"):
        BackboneFeatures(gym.make("silri/FetchReach-v0"))
    with pytest.raises(ValueError, match="dtype must be a float type"):
        BackboneFeatures(image_env(), dtype=np.uint8)
    with pytest.raises(ValueError, match="found no feature-map key"):
        CachedFeaturesExtractor(image_env().observation_space)


def test_the_features_tasks_hold_feature_maps_and_the_zoo_trains_them_with_the_cached_extractor():
    from sb3_silri.zoo.config import default_config, read_config

    env = gym.make("silri/FetchReachFeatures-v0", image_size=SIZE, copilot_profile="unskilled", gating="sop")
    space = env.observation_space
    assert space["side_image"].shape == (512, 2, 2) and space["side_image"].dtype == np.float16
    assert space["observation"].shape == (10,)
    obs, _ = env.reset(seed=0)
    assert obs["wrist_image"].dtype == np.float16 and np.isfinite(obs["wrist_image"]).all()
    with pytest.raises(ValueError, match="backbone_kwargs configure observation_mode='features' only"):
        gym.make("silri/FetchReachImage-v0", backbone_kwargs={})
    for algo in ("silri", "hil_serl"):
        model_kwargs = read_config(default_config(algo), "silri/FetchReachFeatures-v0")[0]
        assert model_kwargs["policy_kwargs"]["features_extractor_class"] is CachedFeaturesExtractor


def test_hg_dagger_clones_from_shifted_images_when_asked():
    from sb3_silri import HGDAgger

    def actor_after_one_update(pad: int) -> list[th.Tensor]:
        model = HGDAgger(
            "MultiInputPolicy", image_env(), learning_starts=1000, buffer_size=100, image_augmentation_pad=pad, seed=0
        )
        model.learn(12)  # the SOP human fills D_I
        np.random.seed(0)
        th.manual_seed(0)
        model.train(1, batch_size=8)
        return [p.detach().clone() for p in model.actor.parameters()]

    # HG-DAgger's update draws nothing from torch's RNG: only the shift can make the two differ.
    plain, again, shifted = actor_after_one_update(0), actor_after_one_update(0), actor_after_one_update(4)
    assert all(th.equal(p, q) for p, q in zip(plain, again, strict=True))
    assert any(not th.equal(p, q) for p, q in zip(plain, shifted, strict=True))
