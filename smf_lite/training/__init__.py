"""Training: a trainer that knows nothing of the model (``trainer``), and SMF's stages
(``stages``), what they train on (``data``), their losses (``losses``) and the recipes that
run them in order (``recipes``)."""
