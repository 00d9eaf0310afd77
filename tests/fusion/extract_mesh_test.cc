// Being written (fusion volume tests).
