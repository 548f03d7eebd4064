# Builds @NAME@ against the C ABI runner of the maglev-rt checkout at MAGLEV_ROOT
# (libmaglev_c.so: `cargo build --release -p maglev-c` there).
MAGLEV_ROOT ?= @ROOT@
CC ?= cc
CFLAGS ?= -std=c99 -O2 -ffp-contract=off -Wall -Wextra

@NAME@: controller.c
	$(CC) $(CFLAGS) -I$(MAGLEV_ROOT)/sdk/c controller.c -L$(MAGLEV_ROOT)/target/release -lmaglev_c -Wl,-rpath,$(MAGLEV_ROOT)/target/release -lm -o $@

clean:
	rm -f @NAME@

.PHONY: clean
