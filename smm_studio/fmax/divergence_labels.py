"""The divergences' CLI ids and one-line descriptions, free of torch: every CLI command builds its parser (which
lists them) before it runs, and importing torch takes 2-3 s. `divergences.py` builds the table from these."""

DIVERGENCE_LABELS: dict[str, str] = {
    "rkl": "reverse KL(policy || target), AIRL reward r = l",
    "fkl": "forward KL(target || policy), f-MAX reward r = u = e^l",
    "fairl": "forward KL(target || policy), the released code's FAIRL reward r = -l e^l",
    "js": "Jensen-Shannon, GAIL reward r = log D = -softplus(-l)",
    "js-neglog": "Jensen-Shannon, GAIL reward r = -log(1 - D) = softplus(l) (the f-MAX reward up to a constant)",
    "chi2": "Pearson chi-squared, f(u) = (u - 1)^2, f-MAX reward u^2 - 1",
    "hellinger": "squared Hellinger, f(u) = (sqrt(u) - 1)^2, f-MAX reward sqrt(u) - 1",
    "neyman": "Neyman chi-squared, f(u) = (1 - u)^2 / u, f-MAX reward 2 - 2/u",
}
DIVERGENCE_NAMES: tuple[str, ...] = tuple(DIVERGENCE_LABELS)
