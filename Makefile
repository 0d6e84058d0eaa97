# Two-command set-up: `make demo` and `make test` each create .venv when missing.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
STAMP := $(VENV)/.installed
# The CPU wheel of torch is installed first and pinned, so that the package's
# normal range `torch>=2.4` is already satisfied and no CUDA build is pulled.
TORCH_PIN := torch==2.13.0
# Third-party photographs and test data beside the repository (never copied into it).
RUIG_SHARED ?= ../shared

.PHONY: install test test-fast demo wheel-check clean

$(PY):
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found (set PYTHON=...)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip

# The C kernels are compiled by the install (setup.py): an edited source is rebuilt here.
KERNEL_SOURCES := setup.py ruig/build_flags.py ruig/render/render_kernel.c ruig/metrics/metric_kernel.c ruig/nn/affine_kernel.c

$(STAMP): $(PY) pyproject.toml $(KERNEL_SOURCES)
	$(PIP) install --quiet $(TORCH_PIN)
	$(PIP) install --quiet -e ".[dev]"
	@touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(PY) -m ruff check --select F,E9 ruig scripts tests
	$(PY) -m pytest -n 2

test-fast: $(STAMP)
	$(PY) -m pytest -n 2 -m "not slow"

# The main job on the embedded data: coefficients and figure, a rendering preview, a few
# minutes of training on 2 CPU cores, then restoration of held-back synthetic images.
demo: $(STAMP)
	$(VENV)/bin/ruig-optics water_types=all depth_m=5 range_m=5 plot=true output_dir=demo_out
	$(PY) scripts/render_preview.py demo_out/underwater_types.png --depth-m 5
	rm -rf demo_out/train
	$(VENV)/bin/ruig-train experiment=demo hydra.run.dir=demo_out/train
	$(PY) scripts/demo_restore.py demo_out/train/checkpoints/last.ckpt demo_out/restored_side_by_side.png
	@# Real photographs restored by the shipped restorer, against the baselines and the references.
	@if [ -d "$(RUIG_SHARED)/data/real_paired_lsui" ]; then \
	  $(VENV)/bin/ruig-restore input=$(RUIG_SHARED)/data/real_underwater output=demo_out/real_restored && \
	  $(VENV)/bin/ruig-evaluate synthetic.enabled=false real.input=$(RUIG_SHARED)/data/real_paired_lsui \
	    real.no_reference_metrics=false real.scenes=benchmarks/lsui_scenes.csv output_dir=demo_out/real_pairs && \
	  echo "real photographs: demo_out/real_restored/, demo_out/real_pairs/report.md, demo_out/real_pairs/real_pairs_grid.png"; \
	else echo "skipped the real photographs: $(RUIG_SHARED)/data not found (set RUIG_SHARED)"; fi

wheel-check: $(STAMP)
	$(PY) scripts/check_wheel_install.py

clean:
	rm -rf $(VENV) build dist *.egg-info demo_out outputs multirun ruig/render/_*.so ruig/metrics/_*.so ruig/nn/_*.so
