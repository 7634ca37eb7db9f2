"""Training of the localizers (issue 5): the paper's FFNN with Bayesian regularisation, ..."""
