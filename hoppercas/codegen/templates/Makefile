# Builds the fast sizing library and the example program: make; ./hoppercas_main
# (hoppercas_sizing.c is compiled once, into an object both are linked from)
CC ?= cc
CFLAGS ?= -O2
all: libhoppercas_sizing.so hoppercas_main
hoppercas_sizing.o: hoppercas_sizing.c hoppercas_sizing.h
	$(CC) $(CFLAGS) -fPIC -c hoppercas_sizing.c -o $@
libhoppercas_sizing.so: hoppercas_sizing.o
	$(CC) $(CFLAGS) -shared hoppercas_sizing.o -o $@ -lm
hoppercas_main: main.c hoppercas_sizing.o hoppercas_sizing.h
	$(CC) $(CFLAGS) main.c hoppercas_sizing.o -o $@ -lm
clean:
	rm -f hoppercas_sizing.o libhoppercas_sizing.so hoppercas_main
.PHONY: all clean
