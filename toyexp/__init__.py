"""toyexp: every objective of the paper as one file, a shared conditional network and trainer,
and the paper's toy experiments.

    from toyexp import objectives, nets, train
    net = nets.ConditionalMLP(obs_dim=1, act_shape=1)
    config = train.OptimConfig(steps=2000, batch_size=256, lr=1e-3)
    history = train.fit("mip", net, (obs, act), config, seed=0)
    actions = objectives.get("mip").sample(net, obs, act_shape=1)
"""
