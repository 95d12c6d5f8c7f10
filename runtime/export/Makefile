# Makefile of an exported flexbeam controller (generated folder): `make` builds the controller
# library and the software-in-the-loop example; `make run` writes example.csv.
CC ?= cc
CFLAGS ?= -std=c99 -O2 -Wall -Wextra -pedantic
# the controller's real type (flexbeam export --float): -DFLEXBEAM_FLOAT for float
FLEXBEAM_DEFINES =
CONTROLLER = propagate.c inner.c locate.c controller.c status.c flexbeam_controller_data.c
PLANT = sim.c flexbeam_plant_data.c

.PHONY: all run clean
all: example

libflexbeam_controller.a: $(CONTROLLER:.c=.o)
	$(AR) rcs $@ $^

example: example.o $(PLANT:.c=.o) libflexbeam_controller.a
	$(CC) $(CFLAGS) -o $@ example.o $(PLANT:.c=.o) libflexbeam_controller.a -lm

%.o: %.c flexbeam.h flexbeam_sim.h flexbeam_controller_data.h flexbeam_plant_data.h
	$(CC) $(CFLAGS) $(FLEXBEAM_DEFINES) -c $< -o $@

run: example
	./example --out example.csv

clean:
	rm -f *.o libflexbeam_controller.a example example.csv
