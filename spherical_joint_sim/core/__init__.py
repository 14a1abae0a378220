"""Foundations every layer reads: the parameter table and scene, samples, the ARMA generator, the jit switch."""
