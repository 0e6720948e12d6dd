# Batch calibration of a folder of chamber logs with chambercal.
#
#   make -j8 LOGS=logs OUT=out [CHAMBERCAL=path/to/chambercal]
#
# LOGS holds one log per unit, <unit>.csv or <unit>.csv.gz (chambercal log v1),
# and the pose plan the fixture ran, $(LOGS)/plan.csv (or PLAN=file). For each
# unit the pipeline writes
#
#   $(OUT)/<unit>/plateaus.json   chambercal ingest
#   $(OUT)/<unit>/fit.json        chambercal fit
#   $(OUT)/<unit>/model.json      chambercal thermal
#   $(OUT)/<unit>/report/         chambercal report (index.html, PNGs, datasheet.pdf)
#
# and then the summary of all units in $(OUT)/fleet/ (chambercal fleet). Every
# stage writes its output atomically (a temporary file or folder renamed into
# place), each rule writes only its own target, so `make -j` is safe and a
# failed or killed run never leaves a target Make would take as up to date.
# The report folder's target is its index.html, written in the same atomic
# swap as the rest of the folder. Touching one log rebuilds that unit's four
# artifacts and the fleet summary, nothing else.
#
# Unit names come from the file names and must be Make-safe words (no spaces,
# ':', '%' or '#'); the unit id written in each log must be unique in the
# batch (the fleet summary keys units by it).

LOGS ?= logs
OUT ?= out
PLAN ?= $(LOGS)/plan.csv
CHAMBERCAL ?= chambercal
# Limits file for the PASS/FAIL of the reports and the fleet summary (see
# report/limits.h); empty: the limits of each unit's sensor profile.
LIMITS ?=
# Sensor profile for the fleet summary (nominal zero output, default limits).
FLEET_PROFILE ?=
# Extra options of each stage, e.g. INGEST_FLAGS='--gravity 9.8107'.
INGEST_FLAGS ?=
FIT_FLAGS ?=
THERMAL_FLAGS ?=
REPORT_FLAGS ?=
FLEET_FLAGS ?=

.DELETE_ON_ERROR:
# No built-in implicit rules: every target here has an explicit rule, and
# without them Make does not search RCS/SCCS rules for every log.
MAKEFLAGS += --no-builtin-rules
.SUFFIXES:
.PHONY: all units clean list

CSV_UNITS := $(patsubst $(LOGS)/%.csv,%,$(filter-out $(PLAN),$(wildcard $(LOGS)/*.csv)))
GZ_UNITS := $(patsubst $(LOGS)/%.csv.gz,%,$(filter-out $(PLAN),$(wildcard $(LOGS)/*.csv.gz)))
UNITS := $(sort $(CSV_UNITS) $(GZ_UNITS))
ifneq ($(filter $(CSV_UNITS),$(GZ_UNITS)),)
$(error both <unit>.csv and <unit>.csv.gz in $(LOGS) for: $(filter $(CSV_UNITS),$(GZ_UNITS)); keep one)
endif
ifeq ($(UNITS),)
ifeq ($(filter clean list,$(MAKECMDGOALS)),)
$(error no <unit>.csv or <unit>.csv.gz in LOGS=$(LOGS))
endif
endif

PLATEAUS := $(UNITS:%=$(OUT)/%/plateaus.json)
FITS := $(UNITS:%=$(OUT)/%/fit.json)
MODELS := $(UNITS:%=$(OUT)/%/model.json)
REPORTS := $(UNITS:%=$(OUT)/%/report/index.html)
FLEET := $(OUT)/fleet/index.html

LIMITS_OPT := $(if $(LIMITS),--limits $(LIMITS))

all: $(FLEET)
units: $(REPORTS)

list:
	@echo $(UNITS)

# ingest: one rule per log layout; a static pattern rule per list, so that a
# unit is built from exactly the log it was found from.
$(CSV_UNITS:%=$(OUT)/%/plateaus.json): $(OUT)/%/plateaus.json: $(LOGS)/%.csv $(PLAN)
	mkdir -p $(@D) && $(CHAMBERCAL) ingest $< --plan $(PLAN) $(INGEST_FLAGS) -o $@

$(GZ_UNITS:%=$(OUT)/%/plateaus.json): $(OUT)/%/plateaus.json: $(LOGS)/%.csv.gz $(PLAN)
	mkdir -p $(@D) && $(CHAMBERCAL) ingest $< --plan $(PLAN) $(INGEST_FLAGS) -o $@

$(FITS): $(OUT)/%/fit.json: $(OUT)/%/plateaus.json
	$(CHAMBERCAL) fit $< $(FIT_FLAGS) -o $@

$(MODELS): $(OUT)/%/model.json: $(OUT)/%/fit.json
	$(CHAMBERCAL) thermal $< $(THERMAL_FLAGS) -o $@

$(REPORTS): $(OUT)/%/report/index.html: $(OUT)/%/plateaus.json $(OUT)/%/fit.json \
                                        $(OUT)/%/model.json $(LIMITS)
	$(CHAMBERCAL) report --plateaus $(OUT)/$*/plateaus.json --fit $(OUT)/$*/fit.json \
	  --model $(OUT)/$*/model.json $(LIMITS_OPT) $(REPORT_FLAGS) -o $(@D)

# The summary links to each unit's report, so it waits for all of them.
$(FLEET): $(MODELS) $(FITS) $(REPORTS) $(LIMITS)
	$(CHAMBERCAL) fleet $(MODELS) --fit $(FITS) $(LIMITS_OPT) \
	  $(if $(FLEET_PROFILE),--profile $(FLEET_PROFILE)) $(FLEET_FLAGS) -o $(@D)

clean:
	rm -rf $(PLATEAUS) $(FITS) $(MODELS) $(REPORTS:%/index.html=%) $(OUT)/fleet
