## esp-idf-lib's 1-Wire components from the ESP Component Registry, pinned by version
## (idf.py resolves them into managed_components/ and writes dependencies.lock).
dependencies:
  idf: ">=5.5,<5.6"
  esp-idf-lib/onewire: "==1.1.0"
  esp-idf-lib/ds18x20: "==1.2.8"
