"""The generative-control-policy library the whole project trains through: every objective of
the paper as one file (``objectives/``, the contract in ``objectives/__init__.py``), the shared
conditional networks ``net(obs, x, t)`` (``nets``) and the one training loop ``train.fit`` with
its options in ``train.OptimConfig`` and its steps in ``loop`` (``train.fit_seeds`` trains
several seeds as one batched model, ``batched``). The toy experiments, the Push-T policies and
the tutorial's graders import it.

    from toyexp.gcp import nets, objectives, train
    net = nets.ConditionalMLP(obs_dim=1, act_shape=1)
    history = train.fit("mip", net, (obs, act), train.OptimConfig(steps=2000), seed=0)
    actions = objectives.get("mip").sample(net, obs, act_shape=1)
"""
