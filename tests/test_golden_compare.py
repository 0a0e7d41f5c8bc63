"""The golden comparer's rules (tests/golden_compare.py), each on a hand-made pair that passes and one that fails."""

from golden_compare import diff


def test_errors_below_the_documents_floor_are_equal_above_it_they_are_compared():
    doc = {"transient_peak": 1.0, "max_error_final": 1e-15, "settling_step": 10}
    assert diff(doc, dict(doc, max_error_final=3e-15)) == []  # both under 100 ε
    assert diff(dict(doc, max_error_final=1e-10), dict(doc, max_error_final=2e-10)) != []
    assert diff(doc, dict(doc, settling_step=11)) != []  # integers exactly


def test_a_matrix_entry_is_judged_against_the_whole_matrix():
    want = {"D_h": [[1.5491080640472887e-15], [0.07233812015509683]]}
    assert diff(want, {"D_h": [[8.083811398051921e-16], [0.07233812015509683]]}) == []
    assert diff(want, {"D_h": [[1e-6], [0.07233812015509683]]}) != []  # 1e-6 of 0.07 is a real change
    assert diff(want, {"D_h": [[1.5491080640472887e-15], [0.0723382]]}) != []


def test_a_residual_that_is_zero_in_exact_arithmetic_is_compared_against_its_tolerance():
    want = {"models": [{"tf_deviation": 4.110755594133245e-14}]}
    assert diff(want, {"models": [{"tf_deviation": 2.6041176317942056e-14}]}) == []
    assert diff(want, {"models": [{"tf_deviation": 1e-6}]}) != []  # a model that no longer matches


def test_spectral_radii_on_the_scale_of_the_unit_circle():
    want = {"hidden_spectral_radius": 2.148909820775937e-17, "rho_network": 0.6666666666666686}
    assert diff(want, {"hidden_spectral_radius": 1.9645404297187627e-17, "rho_network": 0.6666666666666675}) == []
    assert diff(want, dict(want, hidden_spectral_radius=1e-6)) != []
    assert diff(want, dict(want, rho_network=0.66667)) != []
