# Two commands do everything on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DEMO_OUT ?= out/demo

# The bundled weights: the exact recipe (see stableplace/data/weights/README.md).
TRAIN_DATA ?= data/train
WEIGHTS ?= stableplace/data/weights
TRAIN_ARGS ?= --epochs 10 --steps-per-epoch 100 --batch-size 16 --seed 0 --threads 1 --quiet
# Intermediate runs of the chain (not bundled): G's first fine-tune, the interim R and D.
RUNS ?= out/runs
# The lighter build of the training parts the baselines G_CD and G_L2G were continued on.
G_DATA ?= data/train_g

# G's chain after its interim run: $(1) variant, $(2) the interim folder, $(3) the first
# fine-tune's folder, $(4) the bundled folder, $(5) the dataset.
define generator_chain
	$(BIN)/stableplace train generator --variant $(1) --data $(5) -o $(3) --init-from $(2) \
		--epochs 16 --steps-per-epoch 100 --batch-size 16 --seed 1 --threads 1 --quiet
	$(BIN)/stableplace train generator --variant $(1) --data $(5) -o $(4) --init-from $(3) \
		--epochs 40 --steps-per-epoch 100 --batch-size 16 --seed 3 --learning-rate 0.0005 \
		--threads 1 --quiet
endef

.PHONY: demo test venv browser bench clean train-data train-data-g weights

venv: $(STAMP)

# Reinstall when the package metadata or the constraints change; torch comes first so that
# pip takes the CPU wheel of the pinned version instead of a CUDA build. constraints.txt
# holds every package at the version the documented figures were made with: an unpinned
# numpy or scipy changed planning results between two machines.
$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/stableplace demo -o $(DEMO_OUT)

# The report tests open HTML in headless Chromium (Debian's package).
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
browser:
	command -v chromium >/dev/null || { $(SUDO) apt-get update -qq && \
		DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq --no-install-recommends chromium; }

# One pytest worker per core; a file's tests stay on one worker so that its module-scoped
# fixtures (a dropped part, a Panda world) are built once.
TEST_WORKERS ?= 2
test: $(STAMP) browser
	$(BIN)/python -m pytest -q -x -n $(TEST_WORKERS) --dist loadfile --durations=15

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_drops.py

train-data: $(STAMP)
	$(BIN)/stableplace dataset build --split train --per-category 11 --drops 1000 \
		--workers 2 --seed 0 -o $(TRAIN_DATA)

train-data-g: $(STAMP)
	$(BIN)/stableplace dataset build --split train --per-category 11 --drops 500 \
		--touching 0 --observations 2 --workers 2 --seed 0 -o $(G_DATA)

# Each network trains on one thread; the runs go two or three at a time on 2 cores.
weights: $(STAMP)
	$(BIN)/stableplace train generator --data $(TRAIN_DATA) -o $(WEIGHTS)/generator_interim $(TRAIN_ARGS)
	$(call generator_chain,ours,$(WEIGHTS)/generator_interim,$(RUNS)/generator_ft1,$(WEIGHTS)/generator,$(TRAIN_DATA))
	$(BIN)/stableplace train refiner --data $(TRAIN_DATA) -o $(RUNS)/refiner_interim $(TRAIN_ARGS)
	$(BIN)/stableplace train discriminator --data $(TRAIN_DATA) -o $(RUNS)/discriminator_interim $(TRAIN_ARGS)
	# Hard negatives for D: R's outputs labelled by the simulator, with the networks of
	# that time (G after its first fine-tune, the interim R).
	mkdir -p $(RUNS)/labeller
	ln -sfn $(abspath $(RUNS))/generator_ft1 $(RUNS)/labeller/generator
	ln -sfn $(abspath $(RUNS))/refiner_interim $(RUNS)/labeller/refiner
	ln -sfn $(abspath $(RUNS))/discriminator_interim $(RUNS)/labeller/discriminator
	$(BIN)/stableplace dataset label-refined $(TRAIN_DATA) --weights $(RUNS)/labeller \
		--per-object 32 --seed 0 --workers 2 --quiet
	$(BIN)/stableplace train refiner --data $(TRAIN_DATA) -o $(WEIGHTS)/refiner \
		--init-from $(RUNS)/refiner_interim --epochs 25 --steps-per-epoch 100 \
		--batch-size 16 --seed 1 --threads 1 --quiet
	$(BIN)/stableplace train discriminator --data $(TRAIN_DATA) -o $(WEIGHTS)/discriminator \
		--init-from $(RUNS)/discriminator_interim --epochs 45 --steps-per-epoch 100 \
		--batch-size 16 --seed 1 --refined-share 0.15 --learning-rate 0.0005 --threads 1 --quiet
	# The baselines: 1000 steps on the training build, then G's chain on the lighter one
	# (6600 steps each, as G).
	$(BIN)/stableplace train generator --variant cd --data $(TRAIN_DATA) -o $(RUNS)/generator_cd_interim $(TRAIN_ARGS)
	$(BIN)/stableplace train generator --variant l2g --data $(TRAIN_DATA) -o $(RUNS)/generator_l2g_interim $(TRAIN_ARGS)
	$(call generator_chain,cd,$(RUNS)/generator_cd_interim,$(RUNS)/generator_cd_ft1,$(WEIGHTS)/generator_cd,$(G_DATA))
	$(call generator_chain,l2g,$(RUNS)/generator_l2g_interim,$(RUNS)/generator_l2g_ft1,$(WEIGHTS)/generator_l2g,$(G_DATA))
	$(BIN)/stableplace train discriminator --variant pn2 --data $(TRAIN_DATA) -o $(WEIGHTS)/discriminator_pn2 $(TRAIN_ARGS)

clean:
	rm -rf $(VENV) out
