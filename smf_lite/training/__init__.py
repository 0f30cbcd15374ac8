"""Training: a trainer that knows nothing of the model (``trainer``) and SMF's stages, their
data, losses and recipes (``stages``)."""
