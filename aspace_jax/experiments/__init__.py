"""The thesis's experiments (ch. 6), one module per table or figure, plus the config runner."""
