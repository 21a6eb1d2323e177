"""What hrcd shows people: text tables now; plots and the HTML report build on them."""
