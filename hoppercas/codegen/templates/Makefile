# Builds the fast sizing library and the example program: make; ./hoppercas_main
CC ?= cc
CFLAGS ?= -O2
all: libhoppercas_sizing.so hoppercas_main
libhoppercas_sizing.so: hoppercas_sizing.c hoppercas_sizing.h
	$(CC) $(CFLAGS) -fPIC -shared hoppercas_sizing.c -o $@ -lm
hoppercas_main: main.c hoppercas_sizing.c hoppercas_sizing.h
	$(CC) $(CFLAGS) main.c hoppercas_sizing.c -o $@ -lm
clean:
	rm -f libhoppercas_sizing.so hoppercas_main
.PHONY: all clean
