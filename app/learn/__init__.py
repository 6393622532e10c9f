"""Learning: the pose-correction network, its training, evaluation, model store and inference.

It knows nothing of robots: it reads datasets (``app.dataset``) and writes models. Modules are imported
where they are used (``app.learn.train``, ``app.learn.inference`` ...) so that importing the package
does not load torch.
"""
